"""Per-decision search with the simulator: the team navigator's candidates scored by rollouts.

At every decision of an episode, for each scenario, M candidate joint goals: the greedy decoding and
M - 1 draws from the decoder at ``temperature`` (each UAV in turn samples its conditional logits /
temperature; 0.1 = the logits x 10). Each candidate is flown in a copy of the scenario to the
episode's end, the team deciding greedily again every ``decision_every`` slots
(``continuation="greedy"``; only at the first ``replans`` decisions when given) or keeping the
candidate's goals (``"hold"``); with ``horizon=h`` a
rollout stops after h decisions and a value of the plan gives the rest: the coverage rate of its
last decision held to the end, or a ``PlanValue`` (the remaining coverage rate of the held goals from
``plan_features``, learned from full rollouts' returns by ``loss=self_improve``). All candidates of all scenarios run in one batched env of B x M scenarios. The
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
from torch import nn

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


PLAN_FEATURES = ("left", "rate_last", "covered_at_goals", "arrival_mean", "arrival_max")


def plan_features(env: UAVNavigationEnv, tracker: TeamTracker, graph, start_count: torch.Tensor,
                  slots_in_decision: int) -> torch.Tensor:
    """[N, 5] what a value of the held goals reads at a rollout's decision boundary (``PLAN_FEATURES``):
    the share of the episode left; the covered fraction over the last decision's slots (its rate);
    the covered fraction with every UAV at its goal (one slot of the radio physics there, on a copy of
    the scenarios' streams, so the rollout's own draws are untouched); each UAV's path length to its
    goal over the distance it can fly in the slots left, clipped to 1, its mean and its maximum.
    ``start_count`` [N, M]: the coverage counts at the decision's start."""
    c, s = env.config, env._state
    grid, position = tracker.grid, s["position_m"]
    left_slots = (c.episode_steps - tracker.steps).clamp_min(1.0)  # [N]
    stay = tracker.goal >= grid.num_cells
    target = torch.where(stay, graph.zone_index(position), grid.cell_zone[tracker.goal.clamp_max(grid.num_cells - 1)])
    at_goal = torch.where(stay[..., None], position, graph.centres_m[target])  # [N, K, 2]
    path_m = graph.potential_m(position, target)  # [N, K]
    arrival = (path_m / c.step_length_m / left_slots[:, None]).clamp(0.0, 1.0)
    streams = env._streams.select(torch.arange(env.num_envs, device=position.device))
    link = env.links(at_goal, streams)
    covered, _ = covered_zones(at_goal, link["sinr"] >= env.sinr_threshold, env.coverage, False, env.plan_index)
    rate = (s["covered_count"] - start_count).mean(-1) / max(slots_in_decision, 1)
    return torch.stack([left_slots / c.episode_steps, rate, covered.float().mean(-1), arrival.mean(-1),
                        arrival.amax(-1)], -1)


def interpolated_rate(features: torch.Tensor) -> torch.Tensor:
    """The hand-made remaining coverage rate [N] from ``plan_features`` [N, 5]: the last decision's
    rate, turning into the rate at the goals as the UAVs arrive: goals - arrival_mean / 2 x (goals - rate)."""
    rate, at_goals, arrival = features[..., 1], features[..., 2], features[..., 3]
    return at_goals - 0.5 * arrival * (at_goals - rate)


class PlanValue(nn.Module):
    """The remaining coverage rate [N] of held goals from ``plan_features`` [N, 5]:
    ``interpolated_rate`` plus a learned correction (an MLP whose last layer starts at zero, so the
    untrained value is the interpolation)."""

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.hidden = int(hidden)
        self.net = nn.Sequential(nn.Linear(len(PLAN_FEATURES), hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                 nn.Linear(hidden, 1))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return interpolated_rate(features) + self.net(features)[..., 0]


def roll_out(env: UAVNavigationEnv, tracker: TeamTracker, goals: torch.Tensor, actor, decision_every: int,
             continuation: str = "greedy", horizon: int | None = None, replans: int | None = None,
             value: PlanValue | None = None, samples: list | None = None) -> torch.Tensor:
    """Fly goals [N, K] from the env's current state (its scenarios and the tracker's records agree)
    to the episode's end, or ``horizon`` decisions then a value of the plan for the rest (``value``, or
    without one the last decision's coverage rate held to the end); with continuation="greedy" the
    network decides again at the first ``replans`` decisions (None: at all of them), then the goals
    are kept. Returns each scenario's final coverage score [N] (mean over zones of F_m / T).

    ``samples``: a list that a rollout to the end (continuation="hold") extends with the value's data,
    one TensorDict [N] per decision boundary: "features" (``plan_features``), "rate" (the covered
    fraction over the slots that followed), "so_far" (the score until then), "boundary" (1, 2, ...)."""
    if continuation == "hold":
        replans = 0
    if samples is not None and (continuation != "hold" or horizon is not None):
        raise ValueError("roll_out: the value's samples come from rollouts to the end with continuation='hold'")
    grid, steps_total = tracker.grid, env.config.episode_steps
    plan = env.plan_index if env.generated else None
    graph = grid.graph.for_plans(plan)
    tracker.goal = goals.clone()
    decisions, start = 0, env._state["covered_count"].clone()
    slots_in_decision, records = 0, []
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
            if samples is not None:
                records.append((plan_features(env, tracker, graph, start, slots_in_decision),
                                env._state["covered_count"].mean(-1) / steps_total))
            if horizon is not None and decisions >= horizon:
                break
            if replans is None or decisions <= replans:
                tracker.goal = greedy_goals(actor, tracker, out, plan)
            start, slots_in_decision = env._state["covered_count"].clone(), 0
    count = env._state["covered_count"]
    left = steps_total - int(tracker.steps[0])
    final = count.mean(-1)
    if left > 0 and value is not None:  # the plan's value: the remaining rate of the held goals
        with torch.no_grad():
            final = final + value(plan_features(env, tracker, graph, start, slots_in_decision)) * left
    elif left > 0:  # the last decision's rate, held to the end
        final = final + (count - start).mean(-1) * (left / max(slots_in_decision, 1))
    final = final / steps_total
    for j, (features, so_far) in enumerate(records):
        samples.append(TensorDict({"features": features, "rate": (final - so_far) / features[:, 0], "so_far": so_far,
                                   "boundary": torch.full_like(so_far, j + 1, dtype=torch.long)},
                                  batch_size=so_far.shape))
    return final


def scores_at_boundary(samples: list, boundary: int, rate, shape: tuple[int, int]) -> torch.Tensor | None:
    """[B, M] final coverage scores that a rollout cut at decision boundary ``boundary`` would give the
    candidates of one ``score_candidates`` call: its score so far plus ``rate(features)`` [N] (a
    remaining coverage rate) over the share of the episode left; None when no rollout reached it."""
    for sample in samples:
        if int(sample["boundary"][0]) == boundary:
            return (sample["so_far"] + rate(sample["features"]) * sample["features"][:, 0]).reshape(shape)
    return None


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
                     horizon: int | None = None, replans: int | None = None, value: PlanValue | None = None,
                     samples: list | None = None) -> tuple[torch.Tensor, int]:
    """(rollout scores [B, M] of the candidates ``goals`` [B, M, K], the slots each rollout flew): every
    candidate rolled out from the real scenarios' visible state (``td``: the env's slot; ``tracker``:
    their records), each real scenario's candidates on one fresh random stream from ``generator``.
    ``value``, ``samples``: as in ``roll_out`` (samples' rows: scenario-major, M candidates each)."""
    b, m = goals.shape[:2]
    index = torch.arange(b, device=goals.device).repeat_interleave(m)
    key = mix64(torch.randint(0, 2**62, (b,), generator=generator)).to(goals.device)
    env, copy = rollouts.copy_in(tracker, td, index, key[index])
    start = float(copy.steps[0])
    scores = roll_out(env, copy, goals.reshape(b * m, -1), actor, decision_every, continuation, horizon, replans,
                      value, samples)
    return scores.reshape(b, m), int(float(copy.steps[0]) - start)


def search_step(actor, rollouts: Rollouts, tracker: TeamTracker, sub, td, num_candidates: int, temperature: float,
                generator: torch.Generator, decision_every: int, continuation: str = "hold",
                horizon: int | None = None, replans: int | None = None, value: PlanValue | None = None,
                samples: list | None = None) -> tuple[torch.Tensor, torch.Tensor, int]:
    """One searched decision of B scenarios: (candidates [B, M, K], their rollout scores [B, M], the
    slots each rollout flew). ``sub``: the actor's inputs; ``td``: the env's slot (positions,
    distances, plan); ``tracker``: the real scenarios' records. The candidates' draws, then one fresh
    random stream per real scenario, come from ``generator``. ``value``, ``samples``: see ``roll_out``."""
    goals = candidates(actor, sub, num_candidates, temperature, generator)  # [B, M, K]
    scores, slots = score_candidates(actor, rollouts, tracker, td, goals, generator, decision_every, continuation,
                                     horizon, replans, value, samples)
    return goals, scores, slots
