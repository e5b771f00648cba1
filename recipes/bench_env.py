"""Benchmark the batched env against a naive numpy env stepped one scenario at a time.

    python recipes/bench_env.py                                   # paper preset, B in 1 64 256 1024
    python recipes/bench_env.py batch_sizes=[1,1024] num_threads=1 device=cpu
    python recipes/bench_env.py --beamformer zf --out outputs/bench_env/zf.json

Measures, for each device (CPU, and CUDA when available) and batch size B:
- ``env.step`` (TorchRL EnvBase + TensorDict, random actions) and the bare kernels
  ``env.simulate_step(action)``, in scenario-steps/s and UAV-steps/s (median and best repeat);
- framework overhead = (env.step time - simulate_step time) / env.step time;
- the ratio to the numpy reference (uav_torchrl.bench.NumpyUAVEnv, one scenario per step, so
  its scenario-steps/s does not depend on B), measured in the same run with the same threads.
Prints an aligned table and writes every number with the machine's description to ``--out``.

Then, at B = ``--variants-batch-size`` (256) on the CPU, the cost of the legal-move masks and of the
``observation="local"`` views: ``env.step`` of the paper preset without masks (the mask function
replaced by a no-op, for this measurement only), with masks (the shipped env), with
``observation="local"`` (masks and views), the mask (``env._mask``) and the views (``local_views``)
alone (with the C kernel of ``views_c`` where it builds, and with the tensor path), and one copy of
the views' bytes (the floor of any kernel that writes them), in wall time and in process CPU time
(the shared machine's load inflates wall time), round-robin over the variants; and the bytes per frame a navigator replay buffer stores
with ``RebuildViews`` (views dropped) against storing the views as float32.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from uav_torchrl.cli import keyvalue_argv  # plain Python: imports neither numpy nor torch


def fail(message: str) -> None:
    """Bad input: one line on stderr, exit code 2 (the recipes' error style)."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        fail(message)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = Parser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 64, 256, 1024], help="scenarios per env (B)")
    p.add_argument("--steps", type=int, default=20, help="timed torch steps per repeat (at least --min-scenario-steps / B)")
    p.add_argument("--min-scenario-steps", type=int, default=100, help="timed scenario-steps per repeat at small B")
    p.add_argument("--numpy-steps", type=int, default=40, help="timed numpy scenario-steps per repeat")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats; medians and minima are reported")
    p.add_argument("--warmup", type=int, default=3, help="untimed steps before the repeats")
    p.add_argument("--device", choices=["all", "cpu", "cuda"], default="all", help="all = cpu, and cuda if available")
    p.add_argument("--num-threads", type=int, default=2, help="torch intra-op threads, also numpy/BLAS threads")
    p.add_argument("--num-uavs", type=int, default=32)
    p.add_argument("--num-antennas", type=int, default=128)
    p.add_argument("--num-subpaths", type=int, default=8)
    p.add_argument("--beamformer", choices=["mrt", "zf", "rzf"], default="mrt")
    p.add_argument("--floorplan", default="paper_hall")
    p.add_argument("--no-numpy-all-zones", action="store_true", help="skip the numpy variant with LoS against every zone")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rng", choices=["batch", "scenario"], default="batch", help="the env's random draws: one generator, or per-scenario streams (fork)")
    p.add_argument("--variants-batch-size", type=int, default=256, help="B for the mask / view cost rows (0: skip)")
    p.add_argument("--variants-steps", type=int, default=8, help="timed steps per repeat of the mask / view rows")
    p.add_argument("--variants-repeats", type=int, default=7, help="repeats of the mask / view rows")
    p.add_argument("--alt-views", type=float, nargs=3, metavar=("S", "SC", "COARSE_CELL_M"), default=None,
                   help="also time observation=local with view_size S, coarse_view_size SC, coarse_cell_m")
    p.add_argument("--profile-batch-size", type=int, default=0,
                   help="also print a torch profile of 3 env.step calls at this B on the CPU, top 10 ops by self CPU time (0: skip)")
    p.add_argument("--out", default="outputs/bench_env/bench_env.json")
    args = p.parse_args(keyvalue_argv(sys.argv[1:] if argv is None else argv))
    for name in ("steps", "repeats", "num_threads", "numpy_steps", "num_uavs", "num_antennas", "num_subpaths", "warmup",
                 "variants_steps", "variants_repeats"):
        if getattr(args, name) < (0 if name == "warmup" else 1):
            fail(f"--{name.replace('_', '-')}={getattr(args, name)}: must be >= {0 if name == 'warmup' else 1}")
    if min(args.batch_sizes) < 1 or args.variants_batch_size < 0 or args.profile_batch_size < 0:
        fail(f"--batch-sizes={args.batch_sizes}, --variants-batch-size={args.variants_batch_size}, "
             f"--profile-batch-size={args.profile_batch_size}: batch sizes must be >= 1 (0 skips the extra rows)")
    return args


ARGS = parse_args()
# BLAS / OpenMP pools read these once, when numpy and torch are first imported.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = str(ARGS.num_threads)

import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import tensordict  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402
from tqdm import tqdm  # noqa: E402

from uav_torchrl.bench import NumpyUAVEnv  # noqa: E402
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv, views_c  # noqa: E402
from uav_torchrl.jsonio import dump_json  # noqa: E402
from uav_torchrl.envs.views import RebuildViews, local_views  # noqa: E402

try:  # optional: also caps pools that ignore the environment variables
    from threadpoolctl import threadpool_limits  # noqa: E402
except ImportError:
    threadpool_limits = None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(devices: list[str]) -> dict:
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    info = {
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "numpy": np.__version__,
        "torch_threads": torch.get_num_threads(),
        "numpy_threads": ARGS.num_threads,
        "threadpoolctl": threadpool_limits is not None,
        "git_commit": commit,
    }
    if "cuda" in devices:
        info["cuda_device"] = torch.cuda.get_device_name(0)
        info["cuda_version"] = torch.version.cuda
    return info


def summary(per_step_s: list[float], scenarios: int, num_uavs: int) -> dict:
    """Median and best of the per-step times of each repeat, and the rates they give."""
    med, best = statistics.median(per_step_s), min(per_step_s)
    return {
        "per_step_s": per_step_s,
        "median_step_s": med,
        "min_step_s": best,
        "scenario_steps_per_s": scenarios / med,
        "scenario_steps_per_s_best": scenarios / best,
        "uav_steps_per_s": scenarios * num_uavs / med,
    }


class TorchTask:
    """Times ``env.step`` (kind "env_step", TensorDict in and out) or the bare ``env.simulate_step``."""

    def __init__(self, env: UAVNavigationEnv, kind: str, steps: int) -> None:
        c, dev = env.config, env.device
        gen = torch.Generator(device=dev).manual_seed(ARGS.seed)
        self.env, self.kind = env, kind
        self.actions = [torch.randint(0, c.num_actions, (env.num_envs, c.num_uavs), generator=gen, device=dev) for _ in range(steps)]
        self.sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
        self.td = env.reset()
        self._run(self.actions[: ARGS.warmup])

    def _run(self, actions) -> None:
        if self.kind == "env_step":
            for a in actions:
                self.td.set(("agents", "action"), a)
                self.env.step(self.td)
        else:
            for a in actions:
                self.env.simulate_step(a)

    def repeat(self) -> float:
        """Seconds per step over one repeat; the reset before it is not timed (one episode per repeat)."""
        self.env.reset()
        self.sync()
        start = time.perf_counter()
        self._run(self.actions)
        self.sync()
        return (time.perf_counter() - start) / len(self.actions)


class NumpyTask:
    """Times NumpyUAVEnv.step, one scenario at a time."""

    def __init__(self, config: UAVEnvConfig, los_all_zones: bool) -> None:
        self.env = NumpyUAVEnv(config, seed=ARGS.seed, los_all_zones=los_all_zones)
        rng = np.random.default_rng(ARGS.seed)
        self.actions = rng.integers(0, config.num_actions, (ARGS.numpy_steps, config.num_uavs))
        self.env.reset()
        for a in self.actions[: ARGS.warmup]:
            self.env.step(a)

    def repeat(self) -> float:
        self.env.reset()
        start = time.perf_counter()
        for a in self.actions:
            self.env.step(a)
        return (time.perf_counter() - start) / len(self.actions)


def fmt_rate(x: float) -> str:
    return f"{x:,.0f}" if x >= 100 else f"{x:,.1f}"


def print_table(result: dict) -> None:
    head = ["device", "B", "step ms", "scen-steps/s", "best", "UAV-steps/s", "sim ms", "sim scen/s", "overhead", "x numpy"]
    rows = []
    for r in result["torch"]:
        s, k = r["env_step"], r["simulate_step"]
        rows.append([
            r["device"], str(r["batch_size"]), f"{s['median_step_s'] * 1e3:.2f}", fmt_rate(s["scenario_steps_per_s"]),
            fmt_rate(s["scenario_steps_per_s_best"]), fmt_rate(s["uav_steps_per_s"]), f"{k['median_step_s'] * 1e3:.2f}",
            fmt_rate(k["scenario_steps_per_s"]), f"{100 * r['framework_overhead']:.1f}%", f"{r['ratio_vs_numpy']:.1f}",
        ])
    for name, n in result["numpy"].items():
        rows.append([f"numpy:{name}", "1", f"{n['median_step_s'] * 1e3:.2f}", fmt_rate(n["scenario_steps_per_s"]),
                     fmt_rate(n["scenario_steps_per_s_best"]), fmt_rate(n["uav_steps_per_s"]), "", "", "", "1.0"])
    width = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, width)))  # noqa: E731
    m, st = result["machine"], result["settings"]
    print(f"\nenv.step, paper preset ({st['floorplan']}, K={st['num_uavs']}, Nt={st['num_antennas']}, L={st['num_subpaths']}, "
          f"{st['beamformer'].upper()}), random actions; {m['cpu_model']}, {m['cpus_usable']} cores, "
          f"{m['torch_threads']} threads; torch {m['torch']}, torchrl {m['torchrl']}")
    print(line(head))
    print(line(["-" * w for w in width]))
    for row in rows:
        print(line(row))
    print("median of repeats (best = fastest repeat); overhead = (env.step - simulate_step) / env.step; "
          "x numpy = torch scen-steps/s / numpy (LoS in range) scen-steps/s")


class VariantTask:
    """Times one mask / view variant at B: env.step (kind "no_mask", "mask", "local") or a pure
    function on the env's current state ("legal_moves": env._mask, "local_views"), or "views_copy": one copy
    of the views' bytes (the two outputs of local_views, into kept tensors), the least any kernel that
    writes them from memory can take; wall and CPU seconds."""

    def __init__(self, config: UAVEnvConfig, kind: str, batch: int) -> None:
        if kind.endswith("_alt"):
            s, sc, cell = ARGS.alt_views
            config = config.replace(view_size=int(s), coarse_view_size=int(sc), coarse_cell_m=cell)
            kind = kind[: -len("_alt")]
        obs = "local" if kind in ("local", "local_views", "local_views_tensor", "views_copy") else config.observation
        self.env = UAVNavigationEnv(config.replace(observation=obs), num_envs=batch, seed=ARGS.seed)
        self.kind = kind
        if kind == "no_mask":
            self.env._mask = lambda position_m: {}  # benchmark only: the env without its mask key
        gen = torch.Generator().manual_seed(ARGS.seed)
        self.actions = [torch.randint(0, config.num_actions, (batch, config.num_uavs), generator=gen)
                        for _ in range(ARGS.variants_steps)]
        self.td = self.env.reset()
        for a in self.actions[:2]:
            self.td.set(("agents", "action"), a)
            self.env.step(self.td)

    def _once(self) -> None:
        env, s, c = self.env, self.env._state, self.env.config
        if self.kind == "legal_moves":
            env._mask(s["position_m"])  # legal_moves against the walls near each UAV's zone, as env.step does
        elif self.kind == "local_views":
            local_views(env.view_tables, s["position_m"], s["covered_count"], s["steps"], s["link_map"], s["plan_index"])
        elif self.kind == "local_views_tensor":  # the tensor path (the kernel switched off for this call)
            kernel, views_c._library = views_c._library, None
            try:
                local_views(env.view_tables, s["position_m"], s["covered_count"], s["steps"], s["link_map"], s["plan_index"])
            finally:
                views_c._library = kernel
        elif self.kind == "views_copy":
            if not hasattr(self, "copies"):
                views = local_views(env.view_tables, s["position_m"], s["covered_count"], s["steps"], s["link_map"], s["plan_index"])
                self.copies = [(v.clone(), torch.empty_like(v)) for v in views]
            for source, target in self.copies:
                target.copy_(source)

    def repeat(self) -> tuple[float, float]:
        self.env.reset()
        for a in self.actions[:2]:  # a state with some coverage and moved UAVs
            self.td.set(("agents", "action"), a)
            self.env.step(self.td)
        wall, cpu = time.perf_counter(), time.process_time()
        for a in self.actions:
            if self.kind in ("no_mask", "mask", "local"):
                self.td.set(("agents", "action"), a)
                self.env.step(self.td)
            else:
                self._once()
        n = len(self.actions)
        return (time.perf_counter() - wall) / n, (time.process_time() - cpu) / n


def buffer_bytes(config: UAVEnvConfig) -> dict:
    """Bytes per frame (one scenario-step, all K UAVs, root and "next") of a navigator buffer."""
    env = UAVNavigationEnv(config.replace(observation="local"), num_envs=2, seed=ARGS.seed)
    frames = env.rollout(3).reshape(-1)
    per_frame = lambda td: sum(v[0].numel() * v.element_size() for v in td.values(True, True))  # noqa: E731
    stored = RebuildViews(env).inv(frames)
    with_views = per_frame(frames)
    compact = per_frame(stored)
    return {
        "bytes_per_frame_rebuild_views": compact,
        "bytes_per_frame_float32_views": with_views,
        "frames_in_4_GB_rebuild_views": int(4e9 // compact),
        "gb_for_1e5_frames_rebuild_views": compact * 1e5 / 1e9,
        "gb_for_1e5_frames_float32_views": with_views * 1e5 / 1e9,
        "keys": sorted(".".join(k) if isinstance(k, tuple) else k for k in stored.keys(True, True)),
    }


def run_variants(config: UAVEnvConfig) -> dict:
    batch = ARGS.variants_batch_size
    kinds = ("no_mask", "mask", "local", "legal_moves", "local_views", "local_views_tensor", "views_copy")
    if ARGS.alt_views:
        kinds += ("local_alt", "local_views_alt")
    tasks = {kind: VariantTask(config, kind, batch) for kind in kinds}
    times = {kind: [] for kind in kinds}
    for _ in tqdm(range(ARGS.variants_repeats), desc="mask / view cost", file=sys.stderr):
        for kind, task in tasks.items():
            times[kind].append(task.repeat())
    out = {"batch_size": batch, "num_uavs": config.num_uavs, "view_size": config.view_size,
           "views_path": "C kernel (views_c)" if views_c.library() is not None else "tensor path",
           "coarse_view_size": config.coarse_view_size, "per_step_wall_s": {}, "per_step_cpu_s": {}}
    for kind in kinds:
        out["per_step_wall_s"][kind] = statistics.median(t[0] for t in times[kind])
        out["per_step_cpu_s"][kind] = statistics.median(t[1] for t in times[kind])
        out.setdefault("all_repeats", {})[kind] = times[kind]
    for basis in ("wall", "cpu"):
        m = out[f"per_step_{basis}_s"]
        out[f"mask_cost_{basis}"] = m["mask"] / m["no_mask"] - 1.0
        out[f"local_vs_rss_{basis}"] = m["local"] / m["mask"] - 1.0
        out[f"views_alone_vs_step_{basis}"] = m["local_views"] / m["mask"]
        out[f"views_copy_vs_step_{basis}"] = m["views_copy"] / m["mask"]
        out[f"mask_alone_vs_step_{basis}"] = m["legal_moves"] / m["no_mask"]
        if ARGS.alt_views:
            out[f"local_alt_vs_rss_{basis}"] = m["local_alt"] / m["mask"] - 1.0
            out[f"views_alt_alone_vs_step_{basis}"] = m["local_views_alt"] / m["mask"]
    out["alt_views"] = ARGS.alt_views
    out["buffer"] = buffer_bytes(config)
    return out


def print_variants(v: dict) -> None:
    print(f"\nmasks and views at B = {v['batch_size']}, K = {v['num_uavs']} (cpu; medians; S = {v['view_size']}, "
          f"Sc = {v['coarse_view_size']}; views: {v['views_path']}):")
    names = {"no_mask": "env.step rss, no mask", "mask": "env.step rss (shipped: with mask)",
             "local": "env.step local (mask + views)", "legal_moves": "the mask alone (env._mask)", "local_views": "local_views alone",
             "local_views_tensor": "local_views, tensor path", "views_copy": "one copy of the views' bytes"}
    if v["alt_views"]:
        names.update({"local_alt": f"env.step local, views {v['alt_views']}", "local_views_alt": "local_views alone, those views"})
    for kind, name in names.items():
        print(f"  {name:36s} {v['per_step_wall_s'][kind] * 1e3:8.2f} ms wall {v['per_step_cpu_s'][kind] * 1e3:8.2f} ms cpu")
    for basis in ("wall", "cpu"):
        print(f"  [{basis}] masks add {100 * v[f'mask_cost_{basis}']:.1f} % to env.step; observation=local adds "
              f"{100 * v[f'local_vs_rss_{basis}']:.1f} % (views alone {100 * v[f'views_alone_vs_step_{basis}']:.1f} % of a step, "
              f"one copy of their bytes {100 * v[f'views_copy_vs_step_{basis}']:.1f} %)")
        if v["alt_views"]:
            print(f"  [{basis}] with views {v['alt_views']}: observation=local adds {100 * v[f'local_alt_vs_rss_{basis}']:.1f} % "
                  f"(views alone {100 * v[f'views_alt_alone_vs_step_{basis}']:.1f} %)")
    b = v["buffer"]
    print(f"  navigator buffer: {b['bytes_per_frame_rebuild_views']:,} bytes per frame with RebuildViews "
          f"({b['gb_for_1e5_frames_rebuild_views']:.2f} GB for 1e5 frames, {b['frames_in_4_GB_rebuild_views']:,} frames in 4 GB); "
          f"{b['bytes_per_frame_float32_views']:,} with float32 views ({b['gb_for_1e5_frames_float32_views']:.1f} GB)")


def profile_step(config: UAVEnvConfig) -> str:
    """torch.profiler table of 3 env.step calls (after 2 warm-up steps) at B = --profile-batch-size, top 10 by self CPU time."""
    from torch.profiler import ProfilerActivity, profile

    b = ARGS.profile_batch_size
    env = UAVNavigationEnv(config, num_envs=b, seed=ARGS.seed)
    gen = torch.Generator().manual_seed(ARGS.seed)
    td = env.reset()

    def step() -> None:
        td.set(("agents", "action"), torch.randint(0, config.num_actions, (b, config.num_uavs), generator=gen))
        env.step(td)

    for _ in range(2):
        step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(3):
            step()
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10)


def main() -> None:
    torch.set_num_threads(ARGS.num_threads)
    if threadpool_limits is not None:
        threadpool_limits(ARGS.num_threads)  # applies until the process exits
    devices = ["cpu"] if ARGS.device in ("all", "cpu") else []
    if ARGS.device in ("all", "cuda"):
        if torch.cuda.is_available():
            devices.append("cuda")
        elif ARGS.device == "cuda":
            sys.exit("--device cuda: torch.cuda.is_available() is False")
    try:
        config = UAVEnvConfig.paper(
            num_uavs=ARGS.num_uavs, num_antennas=ARGS.num_antennas, num_subpaths=ARGS.num_subpaths,
            beamformer=ARGS.beamformer, floorplan=ARGS.floorplan,
        )
    except ValueError as exc:
        fail(str(exc))
    steps_for = {b: min(max(ARGS.steps, math.ceil(ARGS.min_scenario_steps / b)), config.episode_steps - ARGS.warmup)
                 for b in ARGS.batch_sizes}
    numpy_variants = [("los_in_range", False)] + ([] if ARGS.no_numpy_all_zones else [("los_all_zones", True)])
    total = ARGS.repeats * (len(numpy_variants) + 2 * len(devices) * len(ARGS.batch_sizes))
    wall_start = time.perf_counter()
    result = {"machine": machine_info(devices), "settings": {**config.to_dict(), **{
        k: v for k, v in vars(ARGS).items() if k not in ("num_uavs", "num_antennas", "num_subpaths", "beamformer", "floorplan")
    }, "torch_steps_per_batch_size": steps_for}, "numpy": {}, "torch": []}
    # Every measurement is set up (and warmed up) first; then the repeats go round-robin over all of
    # them, so a change in the machine's load (it is shared) hits numpy and torch alike.
    tasks: dict[tuple, TorchTask | NumpyTask] = {}
    for name, all_zones in numpy_variants:
        tasks[("numpy", name)] = NumpyTask(config, all_zones)
    for device in devices:
        for b in ARGS.batch_sizes:
            env = UAVNavigationEnv(config, num_envs=b, device=device, seed=ARGS.seed, rng=ARGS.rng)
            for kind in ("env_step", "simulate_step"):
                tasks[(device, b, kind)] = TorchTask(env, kind, steps_for[b])
    times: dict[tuple, list[float]] = {key: [] for key in tasks}
    with tqdm(total=total, desc="bench_env", unit="run", file=sys.stderr) as bar:
        for r in range(ARGS.repeats):
            for key, task in tasks.items():
                bar.set_postfix_str(f"repeat {r + 1}: {' '.join(map(str, key))}")
                times[key].append(task.repeat())
                bar.update(1)
    for name, _ in numpy_variants:
        result["numpy"][name] = summary(times[("numpy", name)], 1, config.num_uavs)
    reference = result["numpy"]["los_in_range"]["scenario_steps_per_s"]
    for device in devices:
        for b in ARGS.batch_sizes:
            row = {"device": device, "batch_size": b, "steps_per_repeat": steps_for[b]}
            for kind in ("env_step", "simulate_step"):
                row[kind] = summary(times[(device, b, kind)], b, config.num_uavs)
            t_env, t_sim = row["env_step"]["median_step_s"], row["simulate_step"]["median_step_s"]
            row["framework_overhead"] = (t_env - t_sim) / t_env
            row["ratio_vs_numpy"] = row["env_step"]["scenario_steps_per_s"] / reference
            result["torch"].append(row)
    if ARGS.variants_batch_size > 0 and "cpu" in devices:
        result["masks_and_views"] = run_variants(config)
    if ARGS.profile_batch_size > 0:
        result["profile"] = profile_step(config)
    result["wall_time_s"] = time.perf_counter() - wall_start
    result["machine"]["load_average_at_end"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    print_table(result)
    if "masks_and_views" in result:
        print_variants(result["masks_and_views"])
    if "profile" in result:
        print(f"\ntorch profile of 3 env.step calls at B = {ARGS.profile_batch_size} (cpu, {ARGS.num_threads} threads), "
              f"top 10 ops by self CPU time:\n{result['profile']}")
    out = Path(ARGS.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dump_json(result, out)  # standard JSON: non-finite numbers as null
    print(f"wrote {out} ({result['wall_time_s']:.0f} s)")


if __name__ == "__main__":
    main()
