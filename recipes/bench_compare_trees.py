"""A/B timing of env.step in two (or more) source trees, e.g. this commit against the one before a change.

    python recipes/bench_compare_trees.py --trees before=git:a80c385 after=.
    python recipes/bench_compare_trees.py --trees before=git:a80c385 after=. --batch-sizes 1024 --beamformers mrt \\
        --observations rss --rounds 6
    python recipes/bench_compare_trees.py --trees hall=. 'gen=.@{"floorplan": "generated"}'

A tree is a folder (PYTHONPATH = it) or ``git:COMMIT``, exported from this repository with ``git
archive`` into a temporary folder; JSON env overrides may follow an '@'. One process per tree (one
torch thread) keeps an env per setting (B x beamformer x observation, on the paper preset plus
--overrides; 2 warm-up steps when made). Each round goes through the settings and, for each, asks
every tree in turn for --steps timed env.step calls with random actions (wall and process CPU
time), the tree order alternating from one request to the next (ABBA), so the trees are timed
seconds apart under the same load. Prints, per setting, the median ms per step of each tree and
the speed-up of each tree over the first (its median time / theirs); --out saves JSON.
"""
import argparse, itertools, json, os, statistics, subprocess, sys, tempfile

from uav_torchrl.jsonio import dump_json

CHILD = r'''
import sys, time, json, torch
torch.set_num_threads(1)
from uav_torchrl.envs import UAVNavigationEnv
envs = {}
for line in sys.stdin:  # one request per line: {"setting", "overrides", "steps", "warmup"}
    req = json.loads(line)
    if req["setting"] not in envs:
        kw = dict(req["overrides"])
        B = kw.pop("B")
        env = UAVNavigationEnv(num_envs=B, seed=0, **kw)
        envs[req["setting"]] = [env, env.reset(), torch.Generator().manual_seed(0), 0]
    entry = envs[req["setting"]]
    env, td, gen = entry[0], entry[1], entry[2]
    B, K, A = env.num_envs, env.config.num_uavs, env.config.num_actions
    wall, cpu = [], []
    for i in range((0 if entry[3] else req["warmup"]) + req["steps"]):
        if env._state["steps"][0] >= env.config.episode_steps:
            td = env.reset()
        td["agents", "action"] = torch.randint(0, A, (B, K), generator=gen)
        t, c = time.perf_counter(), time.process_time()
        td = env.step(td)["next"].clone()
        if entry[3] or i >= req["warmup"]:
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    entry[1], entry[3] = td, 1
    print(json.dumps({"wall_s": wall, "cpu_s": cpu}), flush=True)
'''


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2 (the recipes' error style)
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def parse_args(argv=None) -> argparse.Namespace:
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trees", nargs="+", required=True, help="name=folder or name=git:COMMIT, optionally @{json overrides}")
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--steps", type=int, default=3, help="timed env.step calls per setting, tree and round")
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--beamformers", nargs="+", default=["mrt", "zf"], choices=["mrt", "zf", "rzf"])
    p.add_argument("--observations", nargs="+", default=["rss", "local"], choices=["rss", "map", "local"])
    p.add_argument("--overrides", default="{}", help="JSON env overrides for every tree")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.rounds < 1 or a.steps < 1 or min(a.batch_sizes) < 1:
        fail(f"--rounds={a.rounds}, --steps={a.steps}, --batch-sizes={a.batch_sizes}: each must be >= 1")
    return a


def json_arg(text: str, what: str) -> dict:
    try:
        value = json.loads(text or "{}")
    except json.JSONDecodeError as exc:
        fail(f"{what}={text!r}: not JSON ({exc})")
    if not isinstance(value, dict):
        fail(f"{what}={text!r}: must be a JSON object of env overrides")
    return value


def resolve_trees(specs: list[str], workdir: str) -> dict[str, tuple[str, dict, str]]:
    """name -> (folder, overrides, label with the commit)."""
    trees = {}
    for spec in specs:
        name, sep, rest = spec.partition("=")
        if not sep or not name:
            fail(f"--trees {spec!r}: expected name=folder or name=git:COMMIT")
        where, _, extra = rest.partition("@")
        if where.startswith("git:"):
            commit = where[4:]
            sha = subprocess.run(["git", "rev-parse", "--short", commit], capture_output=True, text=True)
            if sha.returncode != 0:
                fail(f"--trees {spec!r}: {commit!r} is not a commit of this repository")
            folder = os.path.join(workdir, f"{name}-{sha.stdout.strip()}")
            os.makedirs(folder)
            archive = subprocess.Popen(["git", "archive", commit], stdout=subprocess.PIPE)
            subprocess.run(["tar", "-x", "-C", folder], stdin=archive.stdout, check=True)
            archive.wait()
            label = sha.stdout.strip()
        else:
            folder = os.path.abspath(where)
            if not os.path.isdir(os.path.join(folder, "uav_torchrl")):
                fail(f"--trees {spec!r}: {folder} holds no uav_torchrl package")
            head = subprocess.run(["git", "-C", folder, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
            dirty = subprocess.run(["git", "-C", folder, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
            label = (head.stdout.strip() or folder) + ("+changes" if dirty.stdout.strip() else "")
        trees[name] = (folder, json_arg(extra, f"--trees {name}@"), label)
    return trees


def main() -> None:
    a = parse_args()
    common = json_arg(a.overrides, "--overrides")
    settings = {f"B={b} {bf} {obs}": {"B": b, "beamformer": bf, "observation": obs}
                for b, bf, obs in itertools.product(a.batch_sizes, a.beamformers, a.observations)}
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as workdir:
        trees = resolve_trees(a.trees, workdir)
        times = {t: {s: {"wall_s": [], "cpu_s": []} for s in settings} for t in trees}
        children = {name: subprocess.Popen([sys.executable, "-c", CHILD], cwd=folder, env=dict(env, PYTHONPATH=folder),
                                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                    for name, (folder, _, _) in trees.items()}
        load = [os.getloadavg()]
        try:
            for r in range(a.rounds):
                for i, (s, v) in enumerate(settings.items()):
                    order = list(trees) if (r + i) % 2 == 0 else list(trees)[::-1]  # ABBA: cancels order effects
                    for name in order:
                        child = children[name]
                        request = {"setting": s, "overrides": {**common, **trees[name][1], **v}, "steps": a.steps, "warmup": 2}
                        child.stdin.write(json.dumps(request) + "\n")
                        child.stdin.flush()
                        answer = child.stdout.readline()
                        if not answer:
                            last = (child.stderr.read().strip().splitlines() or ["(no output)"])[-1]
                            print(f"error: tree {name} ({trees[name][0]}) failed on {s}: {last}", file=sys.stderr)
                            sys.exit(1)
                        for basis, values in json.loads(answer).items():
                            times[name][s][basis] += values
                load.append(os.getloadavg())
        finally:
            for child in children.values():
                child.kill()
                child.wait()
    names = list(trees)
    median = {t: {s: {b: statistics.median(v[b]) for b in v} for s, v in times[t].items()} for t in names}
    print(f"env.step, ms per step (medians of {a.rounds} rounds x {a.steps} steps, one thread); "
          f"load average {load[0][0]:.1f} at the start, {load[-1][0]:.1f} at the end")
    print("trees: " + ", ".join(f"{t} = {trees[t][2]}" for t in names))
    head = f"{'setting':22s}" + "".join(f"{t + ' wall':>14s}{t + ' cpu':>13s}" for t in names)
    head += "".join(f"{'x ' + t + ' wall':>16s}{'cpu':>7s}" for t in names[1:])
    print(head)
    for s in settings:
        row = f"{s:22s}" + "".join(f"{median[t][s]['wall_s'] * 1e3:14.1f}{median[t][s]['cpu_s'] * 1e3:13.1f}" for t in names)
        for t in names[1:]:
            row += f"{median[names[0]][s]['wall_s'] / median[t][s]['wall_s']:16.2f}"
            row += f"{median[names[0]][s]['cpu_s'] / median[t][s]['cpu_s']:7.2f}"
        print(row)
    print(f"x T = the first tree's median time / T's (the speed-up of T)")
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        dump_json({"trees": {t: list(v) for t, v in trees.items()}, "rounds": a.rounds, "steps": a.steps,
                   "load_average": load, "times": times, "median": median}, a.out, indent=1)


if __name__ == "__main__":
    main()
