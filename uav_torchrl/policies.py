"""Policies on the plain env: a training checkpoint (``load_policy``) or goals flown as moves (``GoalPolicy``).

- ``load_policy(path, env)``: the greedy policy of any checkpoint this package writes: the paper's DQN
  family and the navigator (a QValueActor), the team navigator (a ``GoalPolicy``), DRL-EC3 (its actor).
- ``GoalPolicy``: a goal policy (reads the team observation, writes ("agents", "goal")) as a move policy
  of UAVNavigationEnv: it keeps a ``TeamTracker`` of what the env shows, asks for goals every
  ``decision_every`` slots and flies them along the zone graph.
- ``SearchPolicy``: the team navigator with per-decision search (M candidates scored by rollouts).
The planners (random, greedy, Lloyd, frontier, GA, MILP) are policies of the same kind: baselines/.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.modules import ProbabilisticActor

from uav_torchrl.checkpoint import NAVIGATOR_FIELDS, check_compatible, load_checkpoint
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import (
    ACTION_KEY,
    GOAL_KEY,
    POSITION_KEY,
    TeamTracker,
    _key,
    _plan,
    goal_grid,
    goal_moves,
    team_observation,
)
from uav_torchrl.envs.uav_env import fresh_episode
from uav_torchrl.models.builders import make_actor, make_qnet, model_name, navigator_shapes
from uav_torchrl.models.ec3 import make_ec3_actor
from uav_torchrl.models.team import fresh_team_actor, make_team_actor, team_settings
from uav_torchrl.search import PlanValue, Rollouts, check_search, search_step

EC3_ALGORITHM = "drl_ec3"  # a DRL-EC3 checkpoint's "algorithm" entry
# env fields the DRL-EC3 actor's shapes and meaning depend on (grid_size: the JSAC state has a score per zone)
EC3_SHAPE_FIELDS = ("num_uavs", "action_mode", "state", "grid_size")


def load_policy(checkpoint_path: str, env, *, search: int = 1, weights: str = "trained",
                search_options: dict | None = None) -> TensorDictModule:
    """The greedy policy of a training checkpoint, for ``env`` (a UAVNavigationEnv or a TransformedEnv over one).

    The returned module reads the env's TensorDict and writes ("agents", "action") (plus
    "action_value" and "chosen_action_value"); it is in eval mode with gradients off. A
    checkpoint whose env config has another number of UAVs, actions or observation mode raises
    a one-line ValueError. A navigator checkpoint (model=navigator) loads into an env with any
    num_uavs and floorplan whose views have the shapes it was trained on. A team navigator
    checkpoint (model=team) returns a ``GoalPolicy`` that writes moves on any discrete-action env; for
    it, ``weights="fresh"`` gives the same network with its initial weights and ``search=M`` (M > 1)
    per-decision search over M candidates (``uav_torchrl.search``, options in ``search_options``). A
    DRL-EC3 checkpoint (recipes/ddpg_ec3_train.py) gives its deterministic actor.
    """
    ckpt = load_checkpoint(checkpoint_path)
    if ckpt.get("algorithm") == EC3_ALGORITHM:
        return load_drl_ec3_policy(checkpoint_path, env)
    base = getattr(env, "base_env", env)
    config = base.config
    model_cfg = {"name": "paper", **ckpt["model_cfg"]}
    if model_cfg["name"] == "team":  # goals turned into moves inside: any K, floor plan and observation mode
        return load_team_policy(ckpt, base, checkpoint_path, search=search, weights=weights, search_options=search_options)
    if search != 1 or weights != "trained":
        raise ValueError(f"checkpoint {checkpoint_path!r}: search and weights='fresh' are options of team navigator checkpoints only")
    if model_name(model_cfg) == "navigator":
        # the shared per-UAV network: any num_uavs, any floor plan; the inputs' shapes must agree
        check_compatible(ckpt["env_config"], config, checkpoint_path, NAVIGATOR_FIELDS)
        now = navigator_shapes(base.observation_spec)
        diff = [f"{k}: checkpoint {model_cfg[k]!r} vs env {now[k]!r}" for k in now if _listed(model_cfg[k]) != _listed(now[k])]
        if diff:
            raise ValueError(f"checkpoint {checkpoint_path!r} expects other navigator inputs ({'; '.join(diff)})")
    else:
        check_compatible(ckpt["env_config"], config, checkpoint_path)
    plugin = ":" in model_name(model_cfg)  # a plug-in is rebuilt from the env's spec (it must be importable)
    qnet = make_qnet(config, dueling=model_cfg["dueling"], head_hidden=model_cfg.get("head_hidden", 128), model=model_cfg,
                     observation_spec=base.observation_spec if plugin else None)
    qnet.load_state_dict(ckpt["model"])
    qnet.eval().requires_grad_(False)
    return make_actor(config, qnet, base.full_action_spec_unbatched, model=model_cfg).to(base.device)


def _listed(value):
    return list(value) if isinstance(value, (list, tuple)) else value


WEIGHTS = ("trained", "fresh")


def init_seed(ckpt: dict) -> int:
    """The seed the checkpoint's network was initialised from: model_cfg["init_seed"] where recorded,
    else the run's seed (cfg.seed: the team learners seed torch with it and build the actor before
    any other draw from torch's global generator; for checkpoints/team_navigator_paper_hall.pt, 0)."""
    seed = ckpt["model_cfg"].get("init_seed", (ckpt.get("cfg") or {}).get("seed"))
    if seed is None:
        raise ValueError("weights='fresh': the checkpoint records neither model_cfg.init_seed nor cfg.seed")
    return int(seed)


def load_team_policy(ckpt: dict, env, path: str = "checkpoint", *, search: int = 1, weights: str = "trained",
                     search_options: dict | None = None) -> GoalPolicy:
    """The greedy team navigator of a checkpoint as a move policy of ``env`` (any K, floor plan and
    observation mode; action_mode must be discrete), in eval mode with gradients off.

    weights="fresh": the same network with the weights it was initialised with (``init_seed``), so
    the learning can be measured against its own decoder. search=M > 1: per-decision search over M
    candidates (``uav_torchrl.search.SearchPolicy``; search_options: temperature, continuation,
    replans, horizon, value: "learned" (the checkpoint's plan value at the horizon, where it has one)
    or "rate"))."""
    if env.config.action_mode != "discrete":
        raise ValueError(f"checkpoint {path!r} is a team navigator: it flies discrete moves; "
                         f"the env has action_mode={env.config.action_mode!r}")
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: must be one of {WEIGHTS}")
    settings = team_settings(ckpt["model_cfg"])
    if weights == "fresh":
        actor = fresh_team_actor(settings, init_seed(ckpt), log_prob=False)
    else:
        actor = make_team_actor(settings, log_prob=False)  # acting only
        try:
            actor.load_state_dict(ckpt["model"])
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[-1].strip()
            raise ValueError(f"checkpoint {path!r}: its weights do not fit this version's team network ({first})") from None
    actor.eval().requires_grad_(False)
    if search != 1:  # search_options only matter with search
        options = dict(search_options or {})
        value = plan_value(ckpt, path, options.pop("value", "learned"))
        return SearchPolicy(actor.to(env.device), env, settings["decision_every"], settings["cell_stride"],
                            num_candidates=search, value=None if value is None else value.to(env.device), **options)
    return GoalPolicy(actor.to(env.device), env, settings["decision_every"], settings["cell_stride"])


VALUES = ("learned", "rate")


def plan_value(ckpt: dict, path: str = "checkpoint", value: str = "learned") -> PlanValue | None:
    """The checkpoint's value of joint plans (``search.PlanValue``, saved by ``loss=self_improve`` with
    ``loss.value_updates > 0``) for rollouts cut at a horizon; None (the last decision's rate held)
    for value="rate" or a checkpoint without one. Independent of ``weights``: it scores plans, it
    does not make them."""
    if value not in VALUES:
        raise ValueError(f"search_options.value={value!r}: must be one of {VALUES}")
    record = ckpt.get("plan_value")
    if value == "rate" or record is None:
        return None
    module = PlanValue(record["hidden"])
    try:
        module.load_state_dict(record["state"])
    except RuntimeError as exc:
        raise ValueError(f"checkpoint {path!r}: its plan value does not fit this version's PlanValue "
                         f"({str(exc).strip().splitlines()[-1].strip()})") from None
    return module.eval().requires_grad_(False)


def team_policy(actor: ProbabilisticActor, config, settings: dict, device: str = "cpu", seed: int = 0) -> GoalPolicy:
    """The actor as a move policy of the plain env (evaluation, rendering, figures). For generated
    halls the goal grid is built on the pool of ``seed``, the first evaluation seed's (evaluate_policy's
    env draws its pool from it); on another pool ``GoalPolicy.bind_env`` rebuilds it."""
    template = UAVNavigationEnv(config, num_envs=1, device=device, seed=seed)
    return GoalPolicy(actor, template, settings["decision_every"], settings["cell_stride"])


def load_drl_ec3_policy(checkpoint_path: str, env) -> TensorDictModule:
    """The deterministic DRL-EC3 actor of a checkpoint, for ``env`` (a UAVNavigationEnv, or a
    TransformedEnv over one). Reads "state", writes ("agents", "action") [B, K, 2]; eval mode,
    no gradients. A checkpoint of another algorithm, another number of UAVs or a discrete env
    raises a one-line ValueError."""
    ckpt = load_checkpoint(checkpoint_path)
    if ckpt.get("algorithm") != EC3_ALGORITHM:
        raise ValueError(f"checkpoint {checkpoint_path!r} is not a DRL-EC3 checkpoint (algorithm "
                         f"{ckpt.get('algorithm', 'dqn')!r})")
    base = getattr(env, "base_env", env)
    # fields a checkpoint predates take their defaults (an old checkpoint's state is "uav")
    ckpt_env = {**UAVEnvConfig().to_dict(), **ckpt["env_config"]}
    fields = EC3_SHAPE_FIELDS if base.config.state == "jsac" else tuple(f for f in EC3_SHAPE_FIELDS if f != "grid_size")
    check_compatible(ckpt_env, base.config, checkpoint_path, fields=fields)
    model_cfg = ckpt["model_cfg"]
    actor = make_ec3_actor(base.config, tuple(model_cfg["hidden"]), model_cfg.get("head", "angle"))
    actor.load_state_dict(ckpt["actor"])
    return actor.eval().requires_grad_(False).to(base.device)


class GoalPolicy(TensorDictModuleBase):
    """A goal policy as a move policy of the plain env (any driver of UAVNavigationEnv can use it).

    goal_policy: a module that reads the team observation keys and writes ("agents", "goal") (e.g. the
    team navigator's ProbabilisticActor). Every ``decision_every`` slots of an episode it is asked again;
    in between, the UAVs fly their goals. The tracker is rebuilt when a new episode starts.
    """

    in_keys = [POSITION_KEY, ("agents", "sinr_db"), ("agents", "distance_m"), "coverage_score"]
    out_keys = [ACTION_KEY]

    def __init__(self, goal_policy, env, decision_every: int = 10, cell_stride: int = 2, seed: int = 0) -> None:
        super().__init__()
        self.goal_policy = goal_policy
        self.decision_every = int(decision_every)
        self.cell_stride = cell_stride
        self.grid = goal_grid(env, cell_stride)
        self.pool_seeds = env.pool.seeds if env.generated else None
        self.config = env.config
        self.tracker: TeamTracker | None = None
        self._rng = torch.Generator(device=env.device)
        self.set_seed(seed)

    def set_seed(self, seed: int) -> None:
        """Reseed the decoding order's stream and forget the tracker: an episode run after set_seed(s)
        is the same whatever ran before it (evaluation reseeds every episode)."""
        self._rng.manual_seed(int(seed))
        self.tracker = None

    def bind_env(self, env) -> None:
        """Fly ``env`` (evaluate_policy calls this): with generated plans the goal grid is rebuilt
        when the env's pool of plans is not the one the policy was built for (the pool follows the
        env's seed, so a policy built for the validation seeds would fly other seeds' plans blind)."""
        if env.generated and env.pool.seeds != self.pool_seeds:
            self.grid = goal_grid(env, self.cell_stride)
            self.pool_seeds = env.pool.seeds
            self.tracker = None

    def choose(self, sub: TensorDictBase, td: TensorDictBase) -> torch.Tensor:
        """The joint goals [B, K] long for the team observation ``sub`` (``td``: the env's slot); a
        subclass may search here (``uav_torchrl.search.SearchPolicy``)."""
        return self.goal_policy(sub).get(GOAL_KEY).long()

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(POSITION_KEY)
        b, k = pos.shape[:2]
        plan = _plan(td)
        fresh = fresh_episode(td)
        if self.tracker is None or self.tracker.goal.shape != (b, k):
            self.tracker = TeamTracker(self.grid, b, k, pos.device, self._rng)
            fresh = torch.ones_like(fresh)
        new = fresh | (self.tracker.steps >= self.config.episode_steps)
        # count the slot that the env just showed (its move is done); a new episode's scenarios are reset after
        self.tracker.observe(pos, td.get(("agents", "sinr_db")), plan)
        if bool(new.any()):
            self.tracker.reset(new)
        decide = (self.tracker.steps % self.decision_every == 0)
        if bool(decide.any()):
            obs = team_observation(self.tracker, pos, td.get(("agents", "sinr_db")), td.get(("agents", "distance_m")),
                                   plan, self.tracker.rank)
            sub = td.select(POSITION_KEY, *(["plan_index"] if plan is not None else [])).clone(False)
            for name, value in obs.items():
                sub.set(_key(name), value)
            goal = self.choose(sub, td)
            self.tracker.goal = torch.where(decide[:, None], goal, self.tracker.goal)
        return td.set(ACTION_KEY, goal_moves(pos, self.tracker.goal, self.grid, self.grid.graph.for_plans(plan)))


class SearchPolicy(GoalPolicy):
    """The team navigator with per-decision search (``uav_torchrl.search``) as a move policy of the plain env.

    actor: the team ProbabilisticActor; env: a template of the env it will fly (its config, and its
    pool for generated plans); num_candidates = M (1: the network alone, as GoalPolicy)."""

    def __init__(self, actor, env, decision_every: int = 10, cell_stride: int = 2, seed: int = 0, *,
                 num_candidates: int = 16, temperature: float = 0.1, continuation: str = "hold",
                 horizon: int | None = None, replans: int | None = None, value: PlanValue | None = None) -> None:
        check_search(num_candidates, temperature, continuation, horizon, replans)
        super().__init__(actor, env, decision_every, cell_stride, seed)
        self.num_candidates, self.temperature = int(num_candidates), float(temperature)
        self.continuation, self.horizon, self.replans = continuation, horizon, replans
        self.value = value  # the plan value at the horizon (None: the last decision's rate held)
        self.rollouts = Rollouts(env.config, self.grid, env)
        self.last_scores: torch.Tensor | None = None  # [B, M] of the last decision (for inspection)
        self.last_candidates: torch.Tensor | None = None  # [B, M, K]
        self.counts = {"rollouts": 0, "rollout_slots": 0}  # candidates rolled out, scenario-slots simulated

    def bind_env(self, env) -> None:
        """GoalPolicy.bind_env, and the rollouts follow the new grid and pool."""
        pool = self.pool_seeds
        super().bind_env(env)
        if self.pool_seeds != pool:
            self.rollouts = Rollouts(env.config, self.grid, env)

    def choose(self, sub, td) -> torch.Tensor:
        if self.num_candidates == 1:
            return super().choose(sub, td)
        b, m = sub.batch_size[0], self.num_candidates
        if bool((self.tracker.steps != self.tracker.steps[0]).any()):
            raise ValueError("SearchPolicy: the scenarios of a batch must be at the same slot of their episodes")
        goals, scores, slots = search_step(self.goal_policy, self.rollouts, self.tracker, sub, td, m, self.temperature,
                                           self._rng, self.decision_every, self.continuation, self.horizon,
                                           self.replans, self.value)
        self.counts["rollouts"] += b * m
        self.counts["rollout_slots"] += b * m * slots
        self.last_scores, self.last_candidates = scores, goals
        return goals[torch.arange(b, device=goals.device), scores.argmax(-1)]
