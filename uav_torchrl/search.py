"""Per-decision search with the simulator: the team navigator's candidates scored by rollouts.

At every decision of an episode, for each scenario, M candidate joint goals: the greedy decoding and
M - 1 draws from the decoder at ``temperature`` (each UAV in turn samples its conditional logits /
temperature; 0.1 = the logits x 10). Each candidate is flown in a copy of the scenario to the
episode's end, the team deciding greedily again every ``decision_every`` slots
(``continuation="greedy"``; only at the first ``replans`` decisions when given) or keeping the
candidate's goals (``"hold"``); with ``horizon=h`` a
rollout stops after h decisions and the coverage rate of its last decision is held to the end (a
value of the plan). All candidates of all scenarios run in one batched env of B x M scenarios. The
candidate with the highest final coverage score is played. M = 1 is the network alone. The policy
on the plain env is ``policies.SearchPolicy`` (``load_policy(path, env, search=M)``); this module
holds the parts (candidates, rollouts), which the self-improvement learner uses too.

The copies are built from what the policy sees (positions, distance, time, coverage counts, plan),
not from the real env: rollouts do not peek at the scenario's future fading. Each real scenario's
candidates share one fresh random stream (``rng="scenario"``): they are compared on the same draws.
(``UAVNavigationEnv.fork`` copies a scenario exactly, fading streams included, where the env itself
is at hand.)
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.envs.goals import TeamTracker, _key, goal_moves, team_observation
from uav_torchrl.envs.streams import ScenarioStreams, mix64
from uav_torchrl.world import covered_zones

CONTINUATIONS = ("greedy", "hold")


def check_search(num_candidates, temperature, continuation, horizon, replans=None) -> None:
    """One-line ValueErrors for the search options."""
    if not isinstance(num_candidates, int) or isinstance(num_candidates, bool) or num_candidates < 1:
        raise ValueError(f"search={num_candidates!r}: the number of candidates must be an integer >= 1 (1 = the network alone)")
    if not float(temperature) > 0:
        raise ValueError(f"temperature={temperature!r}: must be > 0")
    if continuation not in CONTINUATIONS:
        raise ValueError(f"continuation={continuation!r}: must be one of {CONTINUATIONS}")
    if horizon is not None and (not isinstance(horizon, int) or horizon < 1):
        raise ValueError(f"horizon={horizon!r}: must be None (to the episode's end) or an integer >= 1 decisions")
    if replans is not None and (not isinstance(replans, int) or replans < 0):
        raise ValueError(f"replans={replans!r}: must be None (every decision) or an integer >= 0 greedy re-decisions")


def team_td(obs: dict, position_m: torch.Tensor, plan_index: torch.Tensor | None) -> TensorDict:
    """The actor's input TensorDict [B] from ``team_observation``'s flat dict."""
    b, k = position_m.shape[:2]
    td = TensorDict({"agents": TensorDict({"position_m": position_m}, batch_size=(b, k))}, batch_size=(b,))
    if plan_index is not None:
        td.set("plan_index", plan_index)
    for name, value in obs.items():
        td.set(_key(name), value)
    return td


def candidates(actor, td: TensorDict, num_candidates: int, temperature: float,
               generator: torch.Generator | None = None) -> torch.Tensor:
    """[B, M, K] joint goals: candidate 0 the greedy decoding, the rest tempered draws of the decoder
    (from ``generator`` when given). The network runs once per scenario; the decoding per candidate."""
    b = td.batch_size[0]
    td = actor[0](td)  # the network's logits, repulsion, gain weights, arrival times
    dist = actor[-1].get_dist(td)
    greedy = dist.mode
    if num_candidates == 1:
        return greedy[:, None]
    index = torch.arange(b, device=greedy.device).repeat_interleave(num_candidates - 1)
    drawn = actor[-1].get_dist(td[index]).sample_tempered(temperature, generator)
    return torch.cat([greedy[:, None], drawn.reshape(b, num_candidates - 1, -1)], 1)


def greedy_goals(actor, tracker: TeamTracker, out: dict, plan_index) -> torch.Tensor:
    """[N, K]: the network's greedy joint goals for the current slot of a rollout."""
    obs = team_observation(tracker, out["agents/position_m"], out["agents/sinr_db"], out["agents/distance_m"],
                           plan_index, tracker.rank)
    return actor[-1].get_dist(actor[0](team_td(obs, out["agents/position_m"], plan_index))).mode


def lean_step(env: UAVNavigationEnv, moves: torch.Tensor) -> dict[str, torch.Tensor]:
    """One slot of the env for legal moves [N, K] (``goal_moves`` makes only those): the state that a
    rollout needs (positions, distance, time, coverage counts) as ``simulate_step`` updates it, without
    the wall tests, observations and masks. Returns the positions, SINRs (dB) and distances."""
    c, s = env.config, env._state
    displacement = env.directions[moves] * c.step_length_m
    position = s["position_m"] + displacement
    link = env._links(position)
    covered, _ = covered_zones(position, link["sinr"] >= env.sinr_threshold, env.coverage, False, env.plan_index)
    s["position_m"] = position
    s["distance_m"] = s["distance_m"] + torch.linalg.vector_norm(displacement, dim=-1)
    s["steps"] = s["steps"] + 1.0
    s["covered_count"] = s["covered_count"] + covered
    return {"agents/position_m": position, "agents/sinr_db": 10.0 * torch.log10(link["sinr"]),
            "agents/distance_m": s["distance_m"]}


def roll_out(env: UAVNavigationEnv, tracker: TeamTracker, goals: torch.Tensor, actor, decision_every: int,
             continuation: str = "greedy", horizon: int | None = None, replans: int | None = None) -> torch.Tensor:
    """Fly goals [N, K] from the env's current state (its scenarios and the tracker's records agree)
    to the episode's end, or ``horizon`` decisions then the last decision's coverage rate held to the
    end; with continuation="greedy" the network decides again at the first ``replans`` decisions
    (None: at all of them), then the goals are kept. Returns each scenario's final coverage score [N]
    (mean over zones of F_m / T)."""
    if continuation == "hold":
        replans = 0
    grid, steps_total = tracker.grid, env.config.episode_steps
    plan = env.plan_index if env.generated else None
    graph = grid.graph.for_plans(plan)
    tracker.goal = goals.clone()
    decisions, start = 0, env._state["covered_count"].clone()
    slots_in_decision = 0
    while True:
        steps = int(tracker.steps[0])
        if steps >= steps_total:
            break
        moves = goal_moves(env._state["position_m"], tracker.goal, grid, graph)
        out = lean_step(env, moves)
        slots_in_decision += 1
        replanning = replans is None or decisions < replans
        if replanning or horizon is not None:
            tracker.observe(out["agents/position_m"], out["agents/sinr_db"], plan)
        else:
            tracker.steps = tracker.steps + 1.0
        if (steps + 1) % decision_every == 0 and steps + 1 < steps_total:
            decisions += 1
            if horizon is not None and decisions >= horizon:
                break
            if replans is None or decisions <= replans:
                tracker.goal = greedy_goals(actor, tracker, out, plan)
            start, slots_in_decision = env._state["covered_count"].clone(), 0
    count = env._state["covered_count"]
    left = steps_total - int(tracker.steps[0])
    if left > 0:  # the last decision's rate, held to the end
        count = count + (count - start) * (left / max(slots_in_decision, 1))
    return count.mean(-1) / steps_total


class Rollouts:
    """The batched env (B x M scenarios, rng="scenario") and tracker that score candidates.

    ``copy_in(tracker, td, index, keys)``: put the real scenarios' visible state (positions,
    distance, time, coverage counts, plan, goals, ranks) into the rollout scenarios; ``index`` [N]
    names the real scenario of each, ``keys`` [N] their random streams."""

    def __init__(self, config, grid, template: UAVNavigationEnv | None = None) -> None:
        self.config = config.replace(observation="map") if config.observation == "local" else config
        self.grid, self.template = grid, template
        self.env: UAVNavigationEnv | None = None

    def _env(self, n: int) -> UAVNavigationEnv:
        if self.env is None or self.env.num_envs != n:
            self.env = UAVNavigationEnv(self.config, num_envs=n, seed=0, rng="scenario")
            if self.env.generated and self.template is not None and self.template.generated:
                self.env.set_plan_pool(self.template.pool)
            self.env.reset()
        return self.env

    def copy_in(self, tracker: TeamTracker, td, index: torch.Tensor, keys: torch.Tensor):
        env = self._env(index.numel())
        pos = td.get(("agents", "position_m"))
        state = env._state
        state["position_m"] = pos[index].clone()
        state["distance_m"] = td.get(("agents", "distance_m"))[index].clone()
        state["steps"] = tracker.steps[index].clone()
        state["covered_count"] = tracker.covered_count[index].clone()
        state["energy"] = torch.zeros_like(state["distance_m"])
        if env.generated:
            env._set_plans(td.get("plan_index")[index].clone())
        env._streams = ScenarioStreams(keys.clone())
        copy = TeamTracker(self.grid, index.numel(), pos.shape[1], pos.device, torch.Generator().manual_seed(0))
        copy.copy_from(tracker, index)
        return env, copy


def score_candidates(actor, rollouts: Rollouts, tracker: TeamTracker, td, goals: torch.Tensor,
                     generator: torch.Generator, decision_every: int, continuation: str = "hold",
                     horizon: int | None = None, replans: int | None = None) -> tuple[torch.Tensor, int]:
    """(rollout scores [B, M] of the candidates ``goals`` [B, M, K], the slots each rollout flew): every
    candidate rolled out from the real scenarios' visible state (``td``: the env's slot; ``tracker``:
    their records), each real scenario's candidates on one fresh random stream from ``generator``."""
    b, m = goals.shape[:2]
    index = torch.arange(b, device=goals.device).repeat_interleave(m)
    key = mix64(torch.randint(0, 2**62, (b,), generator=generator)).to(goals.device)
    env, copy = rollouts.copy_in(tracker, td, index, key[index])
    start = float(copy.steps[0])
    scores = roll_out(env, copy, goals.reshape(b * m, -1), actor, decision_every, continuation, horizon, replans)
    return scores.reshape(b, m), int(float(copy.steps[0]) - start)


def search_step(actor, rollouts: Rollouts, tracker: TeamTracker, sub, td, num_candidates: int, temperature: float,
                generator: torch.Generator, decision_every: int, continuation: str = "hold",
                horizon: int | None = None, replans: int | None = None) -> tuple[torch.Tensor, torch.Tensor, int]:
    """One searched decision of B scenarios: (candidates [B, M, K], their rollout scores [B, M], the
    slots each rollout flew). ``sub``: the actor's inputs; ``td``: the env's slot (positions,
    distances, plan); ``tracker``: the real scenarios' records. The candidates' draws, then one fresh
    random stream per real scenario, come from ``generator``."""
    goals = candidates(actor, sub, num_candidates, temperature, generator)  # [B, M, K]
    scores, slots = score_candidates(actor, rollouts, tracker, td, goals, generator, decision_every, continuation,
                                     horizon, replans)
    return goals, scores, slots
