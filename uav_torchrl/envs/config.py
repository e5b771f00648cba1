"""UAVEnvConfig: every parameter of the design table, frozen and validated."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from uav_torchrl.physics.link import BEAMFORMERS
from uav_torchrl.world.floorplan import available_floorplans, _resolve
from uav_torchrl.world.generate import GENERATED, MIN_GRID_SIZE

OBSERVATIONS = ("rss", "map", "local")
REWARDS = ("paper", "sinr_db", "log_rate", "coverage", "marginal", "drl_ec3")
ACTION_MODES = ("discrete", "continuous")
STARTS = ("above_bs", "random")
STATES = ("uav", "jsac")  # the global "state" the DRL-EC3 actor reads (uav_torchrl.envs.ec3)
WALL_RULES = ("cancel", "clip")
HISTORY_SLOTS = 4  # the paper's input has 4 channels: the last 4 slots


@dataclass(frozen=True)
class UAVEnvConfig:
    """Parameters of the UAV / massive-MIMO hall. Units are in the names; defaults are the paper preset.

    reward: "paper" (alpha * SINR if SINR > threshold else -1, exactly the paper's formula),
    "sinr_db" (alpha * SINR in dB, else -1), "log_rate" (log2(1 + SINR), else -1), "coverage"
    (-1 without a link, else coverage_weight * this UAV's share of the covered zones / the zones of
    one coverage disk; a zone covered by n UAVs gives each 1/n, so the team reward counts covered
    zones), "marginal" (each UAV's marginal contribution, a difference reward: coverage_weight x
    (the team's covered zones with it minus without it, i.e. the zones only it covers) / the zones
    of one coverage disk; 0 without a link, since it then covers nothing; the team reward is the
    sum) or "drl_ec3" (the reward of Liu et al., JSAC 2018, shared by all UAVs:
    r_t = f_t * sum_k dc_t^k / sum_i de_t^i, Jain fairness of the coverage scores x the number of
    zones covered now (the increase of the zones' covered-slot counts) / the energy of the slot
    summed over UAVs, in units of a full move with a hovering slot costing ``ec3_hover_energy``,
    minus ``ec3_border_penalty`` for each UAV whose move hit the border or a wall; every UAV gets
    this team reward; see envs/ec3.py).

    state: the global ``"state"`` [B, S]: "uav" (x / area, y / area, scaled RSS, link of each UAV,
    S = 4K) or "jsac" (the JSAC state: each zone's coverage score so far, each zone's covered flag
    now, each UAV's x / area, y / area and energy used / (episode_steps x (1 + ec3_hover_energy)),
    S = 2 * num_zones + 3K).

    wall_rule (continuous mode): "cancel" (a move whose segment leaves the area or touches a wall
    is cancelled, the UAV hovers; the discrete mode always does this) or "clip" (the move is cut
    short 0.5 m before the first wall or border on its path). Either way the UAV is flagged crashed.

    start: "above_bs" (the paper's worst case: UAVs 0..K/2-1 above BS 0, the rest above BS 1,
    jittered by up to start_jitter_m) or "random" (uniform over the hall, clear of walls by 1 m;
    the JSAC paper's random take-off).

    action_mode: "discrete" (num_actions moves of step_length_m) or "continuous" (per UAV a
    direction in [-pi, pi) rad and a fraction in [0, 1] of step_length_m).

    observation: "rss" (the paper's input), "map" (zone map) or "local" (per-UAV egocentric views:
    a fine view of view_size^2 cells of view_cell_m, and a coarse view of coarse_view_size^2 cells
    of coarse_cell_m covering the whole hall; see docs/environment.md).

    floorplan: a built-in plan's name, a path to a YAML file, or "generated": procedural halls
    (``world.generate``), a pool of ``plan_pool_size`` plans built once, when the env is made,
    from ``plan_pool_seed`` (None: the env's seed), each scenario drawing its plan from the pool
    (with the env's generator) whenever it is reset. Both fields are ignored for fixed plans.
    """

    num_uavs: int = 32
    num_antennas: int = 128
    num_bs: int = 2
    area_m: float = 500.0
    grid_size: int = 32
    floorplan: str = "paper_hall"
    uav_altitude_m: float = 20.0
    bs_height_m: float = 10.0
    carrier_hz: float = 2.4e9
    bandwidth_hz: float = 20e6
    noise_figure_db: float = 9.0
    tx_power_w: float = 20.0
    pathloss_exponent: float = 3.8
    rician_k_db: float = 6.0
    num_subpaths: int = 8
    angular_spread_deg: float = 10.0
    beamformer: str = "mrt"
    sinr_threshold_db: float = 0.0
    decision_interval_s: float = 1.0
    speed_kmh: float = 10.0
    num_actions: int = 5
    episode_steps: int = 200
    coverage_range_m: float = 3 * 500.0 / 32
    observation: str = "rss"
    reward: str = "paper"
    reward_alpha: float = 1.0
    coverage_weight: float = 1.0
    start_jitter_m: float = 5.0
    action_mode: str = "discrete"
    start: str = "above_bs"
    ec3_hover_energy: float = 1.0
    view_size: int = 15
    view_cell_m: float = 7.8125
    coarse_view_size: int = 9
    coarse_cell_m: float = 109.375
    plan_pool_size: int = 16
    plan_pool_seed: int | None = None
    ec3_border_penalty: float = 1.0
    state: str = "uav"
    wall_rule: str = "cancel"

    @classmethod
    def paper(cls, **overrides: Any) -> "UAVEnvConfig":
        """The paper's setting (docs/design.md, physics), with optional field overrides."""
        return cls().replace(**overrides)

    def replace(self, **overrides: Any) -> "UAVEnvConfig":
        """A validated copy with some fields changed; unknown names raise ValueError."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown UAVEnvConfig field(s) {unknown}; allowed: {sorted(names)}")
        return dataclasses.replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    # derived quantities
    @property
    def step_length_m(self) -> float:
        """Length of one move: speed * decision interval."""
        return self.speed_kmh / 3.6 * self.decision_interval_s

    @property
    def zone_m(self) -> float:
        return self.area_m / self.grid_size

    @property
    def num_zones(self) -> int:
        return self.grid_size**2

    def __post_init__(self) -> None:
        _validate(self)


def _fail(field: str, value: Any, allowed: str) -> None:
    raise ValueError(f"UAVEnvConfig.{field}={value!r}: {allowed}")


def _validate(c: UAVEnvConfig) -> None:
    ints = {
        "num_uavs": 1, "num_antennas": 1, "num_bs": 1, "grid_size": 1, "num_subpaths": 1, "episode_steps": 1,
        "plan_pool_size": 1,
    }
    for name, low in ints.items():
        value = getattr(c, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            _fail(name, value, f"must be an integer >= {low}")
    for name in dataclasses.fields(c):
        value = getattr(c, name.name)
        if name.type == "float" and (
            not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value)
        ):
            _fail(name.name, value, "must be a finite number")
    positive = (
        "area_m", "uav_altitude_m", "carrier_hz", "bandwidth_hz", "tx_power_w", "pathloss_exponent",
        "decision_interval_s", "coverage_range_m", "reward_alpha",
    )
    for name in positive:
        if not getattr(c, name) > 0:
            _fail(name, getattr(c, name), "must be > 0")
    for name in ("speed_kmh", "angular_spread_deg", "bs_height_m", "coverage_weight", "start_jitter_m", "ec3_hover_energy",
                 "ec3_border_penalty"):
        if getattr(c, name) < 0:
            _fail(name, getattr(c, name), "must be >= 0")
    if c.num_bs > 2:
        _fail("num_bs", c.num_bs, "allowed values are 1 or 2 (base stations at (0, 0) and (area_m, area_m))")
    if c.uav_altitude_m == c.bs_height_m:
        _fail("uav_altitude_m", c.uav_altitude_m, "must differ from bs_height_m (the 3-D distance would be 0)")
    if c.start_jitter_m > 0.25 * c.area_m:
        _fail("start_jitter_m", c.start_jitter_m, f"must be <= area_m / 4 = {0.25 * c.area_m}")
    if c.beamformer not in BEAMFORMERS:
        _fail("beamformer", c.beamformer, f"allowed values are {BEAMFORMERS}")
    if c.beamformer in ("zf", "rzf") and c.num_uavs > c.num_antennas:
        _fail("beamformer", c.beamformer, f"zero-forcing needs num_uavs ({c.num_uavs}) <= num_antennas ({c.num_antennas})")
    if c.num_actions not in (5, 9):
        _fail("num_actions", c.num_actions, "allowed values are 5 (hover, N, E, S, W) or 9 (+ diagonals)")
    if c.action_mode not in ACTION_MODES:
        _fail("action_mode", c.action_mode, f"allowed values are {ACTION_MODES}")
    if c.start not in STARTS:
        _fail("start", c.start, f"allowed values are {STARTS}")
    if c.reward == "drl_ec3" and not c.ec3_hover_energy > 0:
        _fail("ec3_hover_energy", c.ec3_hover_energy, "must be > 0 with reward='drl_ec3' (it divides by the slot's energy)")
    if c.state not in STATES:
        _fail("state", c.state, f"allowed values are {STATES}")
    if c.wall_rule not in WALL_RULES:
        _fail("wall_rule", c.wall_rule, f"allowed values are {WALL_RULES}")
    if c.wall_rule == "clip" and c.action_mode != "continuous":
        _fail("wall_rule", c.wall_rule, "'clip' needs action_mode='continuous' (discrete moves are cancelled)")
    if c.observation not in OBSERVATIONS:
        _fail("observation", c.observation, f"allowed values are {OBSERVATIONS}")
    if c.reward not in REWARDS:
        _fail("reward", c.reward, f"allowed values are {REWARDS}")
    for name in ("view_size", "coarse_view_size"):
        value = getattr(c, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1 or value % 2 == 0:
            _fail(name, value, "must be an odd integer >= 1 (the UAV sits in the centre cell)")
    if c.observation == "local":  # the cell sizes only matter (and are only checked) for the views
        per_zone = c.zone_m / c.view_cell_m if c.view_cell_m > 0 else 0.0
        if not (per_zone >= 1 and abs(per_zone - round(per_zone)) < 1e-6):
            _fail("view_cell_m", c.view_cell_m, f"must divide the zone side area_m / grid_size = {c.zone_m} m into an integer number of cells")
        pool = c.coarse_cell_m / c.zone_m
        if not (pool >= 1 and abs(pool - round(pool)) < 1e-6 and round(pool) % 2 == 1):
            _fail("coarse_cell_m", c.coarse_cell_m, f"must be an odd multiple of the zone side {c.zone_m} m")
    if not isinstance(c.floorplan, str):
        _fail("floorplan", c.floorplan, f"must be one of {available_floorplans()}, {GENERATED!r} or a path to a .yaml file")
    if c.plan_pool_seed is not None and (not isinstance(c.plan_pool_seed, int) or isinstance(c.plan_pool_seed, bool)):
        _fail("plan_pool_seed", c.plan_pool_seed, "must be None (use the env's seed) or an integer")
    if c.floorplan == GENERATED:
        if c.grid_size < MIN_GRID_SIZE:
            _fail("grid_size", c.grid_size, f"floorplan={GENERATED!r} needs grid_size >= {MIN_GRID_SIZE}")
    else:
        try:
            _resolve(c.floorplan)
        except ValueError as exc:
            raise ValueError(f"UAVEnvConfig.{exc}") from None
