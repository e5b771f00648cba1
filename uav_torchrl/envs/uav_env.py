"""UAVNavigationEnv: a batched TorchRL EnvBase over the pure physics and world functions.

B scenarios (``batch_size=[num_envs]``) of K UAVs each are simulated at once as tensors; no
Python loop runs over UAVs or scenarios. The layout follows TorchRL's multi-agent envs: per-UAV
entries live under ``"agents"`` with batch size [B, K], team entries at the root.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from uav_torchrl import physics
from uav_torchrl.envs import ec3
from uav_torchrl.envs.config import HISTORY_SLOTS, UAVEnvConfig
from uav_torchrl.envs.streams import ScenarioStreams, scenario_keys
from uav_torchrl.envs.views import COARSE_CHANNELS, FINE_CHANNELS, local_views, scale_sinr, update_link_map, view_tables
from uav_torchrl.world.motion import point_segment_distance_m
from uav_torchrl.world.generate import GENERATED, PlanPool, plan_pool
from uav_torchrl.world.geodesic import zone_distances
from uav_torchrl.world import (
    action_directions,
    clip_move,
    continuous_displacement_m,
    coverage_table,
    covered_zones,
    jain_fairness,
    legal_moves,
    load_floorplan,
    segments_hit_walls,
    move_by,
    move_uavs,
    rasterise_walls,
    wall_index,
    zone_of,
)

AGENT_FEATURES = 4  # per-UAV inputs: x / area, y / area, scaled RSS, link ok
LOCAL_FEATURES = 5  # observation="local": x / area, y / area, t / T, scaled SINR, link ok


def agent_features(config: UAVEnvConfig) -> int:
    """Per-UAV scalars in ("agents", "observation"): 4; observation="local" 5."""
    return LOCAL_FEATURES if config.observation == "local" else AGENT_FEATURES


def state_size(config: UAVEnvConfig) -> int:
    """Length of the global "state": the JSAC state's 2 * num_zones + 3K ("jsac"), else the per-UAV
    features of every UAV (agent_features(config) * K)."""
    if config.state == "jsac":
        return ec3.jsac_state_size(config.num_zones, config.num_uavs)
    return agent_features(config) * config.num_uavs


def base_stations(config: UAVEnvConfig, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """BS positions [NB, 2] in metres, at (0, 0) and (area_m, area_m), and the azimuth [NB] in rad of
    each array's broadside, which points at the hall centre."""
    corners = torch.tensor([[0.0, 0.0], [config.area_m, config.area_m]], device=device)
    broadside = torch.tensor([math.pi / 4, -3 * math.pi / 4], device=device)
    return corners[: config.num_bs], broadside[: config.num_bs]


def scale_rss(rss_dbm: torch.Tensor) -> torch.Tensor:
    """Clip to the paper's bounds [-120, -40] dBm and map to [0, 1]."""
    low, high = physics.RSS_LOW_DBM, physics.RSS_HIGH_DBM
    return (rss_dbm.clamp(low, high) - low) / (high - low)


class UAVNavigationEnv(EnvBase):
    """K UAVs served by massive-MIMO base stations in a walled hall, B scenarios at once.

    ``UAVNavigationEnv(config=None, *, num_envs=1, device="cpu", seed=None, rng="batch", **overrides)``:
    the config defaults to ``UAVEnvConfig.paper()``; keyword overrides replace its fields.
    rng="batch" draws all randomness (start jitter, plans, fading) from one generator for the whole
    batch; rng="scenario" gives every scenario its own counter-based stream (``envs.streams``), so
    ``fork`` can copy a scenario, fading included, into another env.
    Action: ``("agents", "action")`` long [B, K] in [0, num_actions). Every key: docs/environment.md.
    """

    batch_locked = True

    def __init__(
        self,
        config: UAVEnvConfig | None = None,
        *,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        seed: int | None = None,
        rng: str = "batch",
        **overrides: Any,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: must be an integer >= 1")
        if rng not in ("batch", "scenario"):
            raise ValueError(f"rng={rng!r}: must be 'batch' (one generator) or 'scenario' (per-scenario streams)")
        config = (config or UAVEnvConfig.paper()).replace(**overrides)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config = config
        self.num_envs = num_envs
        self._generator = torch.Generator(device=self.device)
        self.rng = rng
        self._streams: ScenarioStreams | None = None  # rng="scenario": set by set_seed
        c, dev = config, self.device

        # Walls: [W, 4] for a fixed plan. For floorplan="generated" a pool of plans is built once from
        # plan_pool_seed (default: the env's seed), each scenario draws one at reset, walls_m is [B, W, 4]
        # (NaN-padded), wall_map [B, G, G], coverage a stacked table indexed by plan_index [B].
        self.generated = c.floorplan == GENERATED
        self.pool: PlanPool | None = None
        self.plan_index: torch.Tensor | None = None
        if not self.generated:
            floorplan = load_floorplan(c.floorplan, c.area_m, c.grid_size)
            self.walls_m = floorplan.walls_m.to(dev)
            self.wall_map = rasterise_walls(floorplan.walls_m, c.area_m, c.grid_size).to(dev)
            self.coverage = coverage_table(floorplan.walls_m, c.area_m, c.grid_size, c.coverage_range_m).to(dev)
            # moves, crashes and masks test each UAV against the walls near its zone only (same answers)
            self.wall_index = wall_index(self.walls_m, c.area_m, c.grid_size, c.step_length_m)
        self.directions = action_directions(c.num_actions).to(dev)
        self.num_plans = c.plan_pool_size if self.generated else 1  # plans in the pool ("plan_index" picks one per scenario)
        self.view_tables = None  # for generated plans: the pool's, built by set_plan_pool
        if c.observation == "local" and not self.generated:
            self.view_tables = view_tables(floorplan.walls_m, c).to(dev)
        self._zone_table = None  # zone_distance_table(), built on first use (shaping)
        self.bs_xy_m, self.broadside_rad = base_stations(c, dev)
        self.noise_w = physics.noise_power_w(c.bandwidth_hz, c.noise_figure_db)
        self.sinr_threshold = 10.0 ** (c.sinr_threshold_db / 10.0)
        self.zones_per_disk = math.pi * c.coverage_range_m**2 / c.zone_m**2
        home = torch.zeros(c.num_uavs, dtype=torch.long)
        if c.num_bs == 2:
            home[c.num_uavs // 2 :] = 1
        self.home_bs = home.to(dev)
        # scenarios per cache block in ``links`` (one block on GPUs)
        self._block = num_envs if self.device.type == "cuda" else max(1, 2048 // (c.num_bs * c.num_uavs))
        self._make_specs()
        self._state: dict[str, torch.Tensor] = {}
        self._obs: TensorDictBase | None = None
        seed = int(torch.randint(0, 2**62, ()).item()) if seed is None else seed
        if self.generated:  # the pool is fixed for the env's life; set_seed only changes which plans are drawn
            pool_seed = int(seed) if c.plan_pool_seed is None else c.plan_pool_seed
            self.set_plan_pool(plan_pool(pool_seed, c.plan_pool_size, float(c.area_m), c.grid_size, float(c.coverage_range_m)))
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        c, B, K, dev = self.config, self.num_envs, self.config.num_uavs, self.device
        h = K if c.observation == "rss" else c.grid_size
        obs_shape = (B, HISTORY_SLOTS, h, h)
        unit = lambda *shape: Bounded(0.0, 1.0, shape=shape, device=dev)  # noqa: E731
        flag = lambda *shape: Categorical(2, shape=shape, dtype=torch.bool, device=dev)  # noqa: E731
        features = agent_features(c)
        self.observation_spec = Composite(
            observation=unit(*obs_shape),
            state=unit(B, state_size(c)),
            coverage=unit(B, 1),
            coverage_score=unit(B, 1),
            fairness=unit(B, 1),
            agents=Composite(
                observation=unit(B, K, features),
                sinr_db=Unbounded(shape=(B, K), device=dev),
                rss_dbm=Unbounded(shape=(B, K), device=dev),
                position_m=Bounded(0.0, c.area_m, shape=(B, K, 2), device=dev),
                crashed=flag(B, K),
                distance_m=Unbounded(shape=(B, K), device=dev),
                shape=(B, K),
                device=dev,
            ),
            shape=(B,),
            device=dev,
        )
        if c.observation == "local":  # the views, and the compact state they are rebuilt from
            del self.observation_spec["observation"]
            s, sc = c.view_size, c.coarse_view_size
            self.observation_spec["agents", "view"] = unit(B, K, len(FINE_CHANNELS), s, s)
            self.observation_spec["agents", "view_coarse"] = unit(B, K, len(COARSE_CHANNELS), sc, sc)
            self.observation_spec["covered_count"] = Bounded(0.0, float(c.episode_steps), shape=(B, c.num_zones), device=dev)
            self.observation_spec["steps"] = Bounded(0.0, float(c.episode_steps), shape=(B, 1), device=dev)
            self.observation_spec["link_map"] = unit(B, c.num_zones)
            self.observation_spec["plan_index"] = Categorical(self.num_plans, shape=(B,), dtype=torch.long, device=dev)
        if self.generated:  # which plan of the pool each scenario flies in
            self.observation_spec["plan_index"] = Categorical(self.num_plans, shape=(B,), dtype=torch.long, device=dev)
        if c.action_mode == "discrete":  # legal moves, for ActionMask / action_mask_key
            self.observation_spec["agents", "action_mask"] = Binary(
                c.num_actions, shape=(B, K, c.num_actions), dtype=torch.bool, device=dev
            )
        self.action_spec = Composite(
            agents=Composite(
                action=self._action_leaf_spec(), shape=(B, K), device=dev
            ),
            shape=(B,),
            device=dev,
        )
        self.reward_spec = Composite(
            reward=Unbounded(shape=(B, 1), device=dev),
            agents=Composite(reward=Unbounded(shape=(B, K, 1), device=dev), shape=(B, K), device=dev),
            shape=(B,),
            device=dev,
        )
        self.done_spec = Composite(
            done=flag(B, 1),
            terminated=flag(B, 1),
            truncated=flag(B, 1),
            agents=Composite(
                done=flag(B, K, 1), terminated=flag(B, K, 1), truncated=flag(B, K, 1), shape=(B, K), device=dev
            ),
            shape=(B,),
            device=dev,
        )

    def _action_leaf_spec(self):
        c, B, K, dev = self.config, self.num_envs, self.config.num_uavs, self.device
        if c.action_mode == "discrete":
            return Categorical(c.num_actions, shape=(B, K), dtype=torch.long, device=dev)
        low = torch.tensor([-math.pi, 0.0], device=dev).expand(B, K, 2)
        high = torch.tensor([math.pi, 1.0], device=dev).expand(B, K, 2)
        return Bounded(low, high, shape=(B, K, 2), device=dev)

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self._generator.manual_seed(int(seed) % 2**63)
            if self.rng == "scenario":
                self._streams = ScenarioStreams(scenario_keys(int(seed), self.num_envs, self.device))

    def _uniform(self, shape) -> torch.Tensor:
        """U(0, 1) [B, ...] from the env's generator or, with rng="scenario", each scenario's stream."""
        if self._streams is not None:
            return self._streams.uniform(shape)
        return torch.rand(shape, generator=self._generator, device=self.device)

    def fork(self, target: "UAVNavigationEnv", index: torch.Tensor) -> TensorDictBase:
        """Copy the full state of scenarios ``index`` [N] long into the N = target.num_envs scenarios of
        ``target`` (same config, both rng="scenario"): positions, distance, time, coverage counters,
        energy, link map, plan, the last slot's outputs and each scenario's random stream. Stepped with
        the same actions, target scenario j then repeats scenario index[j]: bitwise where the CPU's
        vectorised kernels treat a scenario alike in both batches (K = 16, 24, 32, 48 checked), to about
        1e-6 dB in the SINRs otherwise (K = 6, 8). Returns target's current observation."""
        if not isinstance(target, UAVNavigationEnv) or target.config != self.config:
            raise ValueError("fork: the target must be a UAVNavigationEnv of the same config")
        if self.rng != "scenario" or target.rng != "scenario":
            raise ValueError(f"fork: both envs need rng='scenario' (per-scenario streams); they have "
                             f"{self.rng!r} and {target.rng!r}")
        if not self._state:
            raise ValueError("fork: reset the source env first")
        index = torch.as_tensor(index, dtype=torch.long, device=self.device).reshape(-1)
        if index.numel() != target.num_envs or bool(((index < 0) | (index >= self.num_envs)).any()):
            raise ValueError(f"fork: index must hold target.num_envs={target.num_envs} scenarios of 0..{self.num_envs - 1}, "
                             f"got {index.numel()} values in [{int(index.min())}, {int(index.max())}]")
        if self.generated:
            same = target.pool is self.pool or (target.pool.walls_m.shape == self.pool.walls_m.shape and torch.equal(
                target.pool.walls_m.nan_to_num(-1.0), self.pool.walls_m.nan_to_num(-1.0)))  # NaN-padded walls
            if not same:
                raise ValueError("fork: the target's pool of generated plans differs (build both with one plan_pool_seed)")
            target._set_plans(self.plan_index[index].clone())
        target._state = {k: v[index].clone() for k, v in self._state.items()}
        target._obs = {k: v[index].clone() for k, v in self._obs.items()}
        target._streams = self._streams.select(index)
        return target._pack({k: v.clone() for k, v in target._obs.items()})

    def set_plan_pool(self, pool: PlanPool) -> None:
        """Replace the pool of a floorplan="generated" env (e.g. held-out or hand-drawn halls from
        ``world.generate.make_plan_pool``); every scenario is put on plan 0 until its next reset."""
        c = self.config
        if not self.generated:
            raise ValueError(f"set_plan_pool: the env has floorplan={c.floorplan!r}; a pool needs floorplan='generated'")
        if pool.size != c.plan_pool_size or pool.coverage.grid_size != c.grid_size or abs(
            pool.coverage.zone_m * pool.coverage.grid_size - c.area_m
        ) > 1e-6 * c.area_m or pool.coverage.coverage_range_m != c.coverage_range_m:
            raise ValueError(
                f"set_plan_pool: pool of {pool.size} plans, grid {pool.coverage.grid_size}, range "
                f"{pool.coverage.coverage_range_m} m does not match plan_pool_size={c.plan_pool_size}, "
                f"grid_size={c.grid_size}, area_m={c.area_m}, coverage_range_m={c.coverage_range_m}"
            )
        self.pool = pool.to(self.device)
        self.coverage = self.pool.coverage
        # moves, crashes and masks test each UAV against the few walls near its zone in its plan only
        self.wall_index = wall_index(self.pool.walls_m, c.area_m, c.grid_size, c.step_length_m)
        if c.observation == "local":  # views of every plan (a RebuildViews built before this keeps the old ones)
            self.view_tables = view_tables(self.pool.walls_m, c).to(self.device)
        self._zone_table = None  # the new pool's distances are built on first use
        self._set_plans(torch.zeros(self.num_envs, dtype=torch.long, device=self.device))

    def zone_distance_table(self) -> torch.Tensor:
        """Geodesic zone distances (``world.geodesic.zone_distances``) of the env's walls, int16: [M, M]
        for a fixed plan, [P, M, M] for a pool of generated plans; built once per plan or pool."""
        if self._zone_table is None:
            c = self.config
            if self.pool is None:
                table = zone_distances(self.walls_m, c.area_m, c.grid_size)
            else:
                table = torch.stack([zone_distances(w, c.area_m, c.grid_size) for w in self.pool.walls_m.cpu()])
            self._zone_table = table.to(self.device)
        return self._zone_table

    def _move(self, position_m: torch.Tensor, action: torch.Tensor):
        """One slot of moves [B, K, 2] by action (discrete [B, K], continuous [B, K, 2]) under the wall
        rule, each UAV tested against the walls near its zone (``wall_index``: the same answers as
        all the walls). Returns (position_m, crashed, flown_m)."""
        c, walls = self.config, self.wall_index.for_plans(self.plan_index)
        if c.action_mode == "discrete":
            return move_uavs(position_m, action, self.directions, c.step_length_m, walls, c.area_m)
        mover = clip_move if c.wall_rule == "clip" else move_by
        return mover(position_m, continuous_displacement_m(action, c.step_length_m), walls, c.area_m)

    def _set_plans(self, plan_index: torch.Tensor) -> None:
        """Put scenario b on pool plan plan_index[b] ([B] long): walls_m [B, W, 4], wall_map [B, G, G]."""
        self.plan_index = plan_index
        self.walls_m = self.pool.walls_m[plan_index]
        self.wall_map = self.pool.wall_map[plan_index]

    # ---------------------------------------------------------------- physics
    def links(self, position_m: torch.Tensor, streams: ScenarioStreams | None = None) -> dict[str, torch.Tensor]:
        """One slot of the radio physics at positions [B, K, 2]: fresh fading (from the env's generator,
        or from ``streams`` when given), association, precoding.

        Returns received_w [B, K, K] (R[k, j] = p_j |h_{b(j),k}^H w_j|^2), sinr [B, K], rss_dbm [B, K].
        """
        c = self.config
        distance_m, angle_rad = physics.bs_geometry(
            position_m, self.bs_xy_m, self.broadside_rad, c.uav_altitude_m, c.bs_height_m
        )
        gain = physics.large_scale_gain(distance_m, c.carrier_hz, c.pathloss_exponent)  # [B, NB, K]
        serving = physics.association(gain)
        power_w = physics.power_allocation_w(serving, c.tx_power_w)
        coef, path_angle = physics.rician_paths(
            gain, angle_rad, c.rician_k_db, c.num_subpaths, math.radians(c.angular_spread_deg),
            self._generator if streams is None else streams,
        )
        alpha = self.noise_w / power_w if c.beamformer == "rzf" else torch.zeros_like(power_w)  # [B, K]
        phasor = physics.path_phasors(path_angle)
        # Each BS's Gram is built for the UAVs it serves only (physics.served_gram), from the channel
        # of a block of scenarios at a time, which stays in cache (fresh tensors of tens of MB cost
        # more in page faults than in arithmetic). All random draws are made above for the whole
        # batch, so results do not depend on the block size.
        rows, slots = physics.served_columns(serving, c.num_bs)
        per_scenario = rows.numel() // serving.shape[0]  # NB x width rows of h per scenario
        gram = torch.empty(serving.shape[0], c.num_uavs, c.num_uavs, dtype=coef.dtype, device=self.device)
        for start in range(0, serving.shape[0], self._block):
            stop = min(start + self._block, serving.shape[0])
            h = physics.channel_from_phasors(coef[start:stop], phasor[start:stop], c.num_antennas)
            local = (rows[start * per_scenario : stop * per_scenario] - start * c.num_bs * c.num_uavs,
                     slots[start * c.num_uavs : stop * c.num_uavs] - start * per_scenario)
            gram[start:stop] = physics.served_gram(h, serving[start:stop], local)
        precoded = physics.served_precoded_gains(gram, serving, c.beamformer, alpha)
        received_w = physics.served_received_power_w(precoded, power_w)
        sinr, signal_w, _ = physics.sinr(received_w, self.noise_w)
        return {"received_w": received_w, "sinr": sinr, "rss_dbm": physics.w_to_dbm(signal_w)}

    def _links(self, position_m: torch.Tensor) -> dict[str, torch.Tensor]:
        """``links`` of the env's own slots: fading from the scenarios' streams (rng="scenario") or the generator."""
        return self.links(position_m) if self._streams is None else self.links(position_m, self._streams)

    def _start_positions(self) -> torch.Tensor:
        """[B, K, 2]: above the home BS, jittered up to start_jitter_m into the hall, or uniform."""
        c, B, K = self.config, self.num_envs, self.config.num_uavs
        u = self._uniform((B, K, 2))
        if c.start == "random":
            return self._random_clear_positions(u)
        radius = c.start_jitter_m * torch.sqrt(u[..., 0])
        angle = u[..., 1] * (math.pi / 2)
        offset = torch.stack([radius * torch.cos(angle), radius * torch.sin(angle)], -1)
        inward = torch.where(self.home_bs == 0, 1.0, -1.0)[:, None]  # [K, 1]
        return self.bs_xy_m[self.home_bs] + offset * inward

    def _checked_plans(self, plan_index: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """Given plans [B] as long on the env's device; ValueError naming the first reset scenario whose
        plan is not an index into the pool."""
        if tuple(plan_index.shape) != (self.num_envs,) or plan_index.dtype.is_floating_point or plan_index.dtype == torch.bool:
            raise ValueError(f"'plan_index' has shape {tuple(plan_index.shape)} and dtype {plan_index.dtype}: "
                             f"expected an integer tensor of shape {(self.num_envs,)}")
        plan_index = plan_index.to(self.device, torch.long)
        bad = (plan_index < 0) | (plan_index >= self.pool.size)
        if mask is not None:
            bad = bad & mask
        if bool(bad.any()):
            b = int(bad.nonzero()[0, 0])
            raise ValueError(f"'plan_index': scenario {b} asks for plan {int(plan_index[b])}, the pool holds plans "
                             f"0..{self.pool.size - 1} (plan_pool_size={self.config.plan_pool_size})")
        return plan_index

    def _link_map(self, link_map: torch.Tensor, position_m: torch.Tensor, link: dict) -> torch.Tensor:
        c = self.config
        return update_link_map(link_map, position_m, link["sinr"] >= self.sinr_threshold, c.zone_m, c.grid_size)

    def _checked_start(self, position_m: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """Given start positions [B, K, 2] as float on the env's device; ValueError naming the first
        scenario, UAV and position (among the scenarios being reset) that lies outside the hall,
        is not finite, or touches a wall."""
        c, shape = self.config, (self.num_envs, self.config.num_uavs, 2)
        if tuple(position_m.shape) != shape:
            raise ValueError(f"('agents', 'position_m') has shape {tuple(position_m.shape)}: expected {shape}")
        position_m = position_m.to(self.device, torch.float32)
        outside = ~(torch.isfinite(position_m) & (position_m >= 0) & (position_m <= c.area_m)).all(-1)
        on_wall = segments_hit_walls(position_m, position_m, self.walls_m)
        bad = outside | on_wall
        if mask is not None:
            bad = bad & mask.reshape(-1, 1)
        if bool(bad.any()):
            b, k = (int(i) for i in bad.nonzero()[0])
            why = f"outside the hall [0, {c.area_m}]^2" if bool(outside[b, k]) else "on a wall"
            raise ValueError(
                f"('agents', 'position_m'): scenario {b}, UAV {k} starts at {tuple(position_m[b, k].tolist())} m, {why}"
            )
        return position_m

    def _random_clear_positions(self, u: torch.Tensor, clearance_m: float = 1.0) -> torch.Tensor:
        """Uniform positions [B, K, 2], redrawn (a fixed number of rounds) where within 1 m of a wall."""
        position = u * self.config.area_m
        if self.walls_m.shape[-2] == 0:
            return position
        for _ in range(16):
            near = (point_segment_distance_m(position, self.walls_m) < clearance_m).any(-1)
            fresh = self._uniform(position.shape) * self.config.area_m
            position = torch.where(near[..., None], fresh, position)
        return position

    def _observe(self, position_m: torch.Tensor, link: dict, covered: torch.Tensor, history: torch.Tensor | None):
        """Observation tensors for the current slot (one per scenario, not per UAV)."""
        c, B, K = self.config, self.num_envs, self.config.num_uavs
        rss_scaled = scale_rss(link["rss_dbm"])
        link_ok = (link["sinr"] >= self.sinr_threshold).to(position_m.dtype)
        if c.observation == "local":
            time = (self._state["steps"] / c.episode_steps)[:, None].expand(B, K)
            sinr = scale_sinr(10.0 * torch.log10(link["sinr"]))
            agent_obs = torch.stack([position_m[..., 0] / c.area_m, position_m[..., 1] / c.area_m, time, sinr, link_ok], -1)
            return None, agent_obs, agent_obs.transpose(1, 2).reshape(B, -1)
        agent_obs = torch.stack(
            [position_m[..., 0] / c.area_m, position_m[..., 1] / c.area_m, rss_scaled, link_ok], dim=-1
        )
        if c.observation == "rss":
            frame = scale_rss(physics.w_to_dbm(link["received_w"]))[:, None]  # [B, 1, K, K]
            obs = frame.expand(B, HISTORY_SLOTS, K, K) if history is None else torch.cat([history[:, 1:], frame], 1)
        else:
            col, row = zone_of(position_m, c.zone_m, c.grid_size)
            zone = row * c.grid_size + col  # [B, K]
            occupancy = torch.zeros(B, c.num_zones, device=self.device).scatter_(1, zone, 1.0)
            rss_map = torch.zeros(B, c.num_zones, device=self.device).scatter_reduce_(1, zone, rss_scaled, "amax")
            walls = self.wall_map.reshape(-1, c.num_zones).expand(B, -1)  # [1 or B, G, G] -> [B, M]
            obs = torch.stack([walls, occupancy, rss_map, covered.to(walls.dtype)], 1)
            obs = obs.reshape(B, HISTORY_SLOTS, c.grid_size, c.grid_size)
        state = agent_obs.transpose(1, 2).reshape(B, -1)  # [x..., y..., rss..., link...]
        return obs, agent_obs, state

    def _slot_outputs(self, position_m, link, covered, crashed, history) -> dict[str, torch.Tensor]:
        """Everything the env reports for one slot, as a flat dict of tensors (keys as in the TensorDict)."""
        s = self._state
        obs, agent_obs, state = self._observe(position_m, link, covered, history)
        score = s["covered_count"] / s["steps"].clamp_min(1.0)[:, None]  # r_m = F_m / t so far
        if self.config.state == "jsac":
            c = self.config
            max_energy = c.episode_steps * (1.0 + c.ec3_hover_energy)
            state = ec3.jsac_state(score, covered, position_m, s["energy"], c.area_m, max_energy)
        return {
            **({"observation": obs} if obs is not None else self._local_outputs(position_m)),
            "state": state,
            "coverage": covered.to(score.dtype).mean(-1, keepdim=True),
            "coverage_score": score.mean(-1, keepdim=True),
            "fairness": jain_fairness(score)[:, None],
            "agents/observation": agent_obs,
            "agents/sinr_db": 10.0 * torch.log10(link["sinr"]),
            "agents/rss_dbm": link["rss_dbm"],
            "agents/position_m": position_m.clone(),  # copies: editing the output must not move the env
            "agents/crashed": crashed,
            "agents/distance_m": s["distance_m"].clone(),
            **self._mask(position_m),
            **({"plan_index": self.plan_index.clone()} if self.generated and self.config.observation != "local" else {}),
        }

    def _local_outputs(self, position_m: torch.Tensor) -> dict[str, torch.Tensor]:
        """observation="local": the compact scenario state and the two views built from it."""
        s = self._state
        state = {
            "covered_count": s["covered_count"].clone(),
            "steps": s["steps"][:, None].clone(),
            "link_map": s["link_map"].clone(),
            "plan_index": s["plan_index"].clone(),
        }
        view, coarse = local_views(
            self.view_tables, position_m, state["covered_count"], state["steps"], state["link_map"], state["plan_index"]
        )
        return {**state, "agents/view": view, "agents/view_coarse": coarse}

    def _mask(self, position_m: torch.Tensor) -> dict[str, torch.Tensor]:
        """("agents", "action_mask") [B, K, A] in the discrete mode: the moves move_uavs would not cancel."""
        c = self.config
        if c.action_mode != "discrete":
            return {}
        walls = self.wall_index.for_plans(self.plan_index)  # each UAV against the walls near its zone
        return {"agents/action_mask": legal_moves(position_m, self.directions, c.step_length_m, walls, c.area_m)}

    def simulate_reset(
        self,
        mask: torch.Tensor | None = None,
        position_m: torch.Tensor | None = None,
        plan_index: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Bare-tensor reset of the scenarios in ``mask`` [B] bool (all when None); no TensorDict.

        position_m [B, K, 2]: start there instead of the configured start (validated where reset).
        plan_index [B] long (floorplan="generated" only): put the reset scenarios on these pool plans
        instead of drawing them.
        """
        c, B, K, dev = self.config, self.num_envs, self.config.num_uavs, self.device
        if plan_index is not None and not self.generated:
            raise ValueError(f"'plan_index' given to reset, but floorplan={c.floorplan!r} is fixed (only 'generated' has plans)")
        if self.generated:  # the reset scenarios draw their plans (before their start positions)
            if self._streams is None:
                drawn = torch.randint(0, self.pool.size, (B,), generator=self._generator, device=dev)
            else:
                drawn = (self._streams.uniform((B,)) * self.pool.size).long().clamp_max(self.pool.size - 1)
            if plan_index is not None:
                drawn = self._checked_plans(plan_index, mask)
            self._set_plans(drawn if mask is None or not self._obs else torch.where(mask, drawn, self.plan_index))
        if position_m is None:
            position_m = self._start_positions()
        else:
            position_m = self._checked_start(position_m, mask)
            if mask is not None and self._state:  # the scenarios not reset keep their UAVs (ignore the request)
                position_m = torch.where(mask.reshape(B, 1, 1), position_m, self._state["position_m"])
        link = self._links(position_m)
        fresh = {
            "position_m": position_m,
            "distance_m": torch.zeros(B, K, device=dev),
            "steps": torch.zeros(B, device=dev),
            "covered_count": torch.zeros(B, c.num_zones, device=dev),
            "energy": torch.zeros(B, K, device=dev),  # DRL-EC3 energy used so far, units of a full move
        }
        if c.observation == "local":
            fresh["plan_index"] = self.plan_index.clone() if self.generated else torch.zeros(B, dtype=torch.long, device=dev)
            fresh["link_map"] = self._link_map(torch.zeros(B, c.num_zones, device=dev), position_m, link)
        previous, self._state = self._state, fresh
        covered = torch.zeros(B, c.num_zones, dtype=torch.bool, device=dev)
        out = self._slot_outputs(position_m, link, covered, torch.zeros(B, K, dtype=torch.bool, device=dev), None)
        if mask is not None and self._obs:  # no host sync on mask.all(): blend always
            keep = lambda new, old: torch.where(mask.reshape(B, *([1] * (new.dim() - 1))), new, old)  # noqa: E731
            self._state = {k: keep(v, previous[k]) for k, v in fresh.items()}
            out = {k: keep(v, self._obs[k]) for k, v in out.items()}
        self._obs = out
        return out

    def simulate_step(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """Bare-tensor step (the physics kernels without TorchRL): action [B, K] long -> flat dict."""
        c, s = self.config, self._state
        position_m, crashed, flown_m = self._move(s["position_m"], action)
        link = self._links(position_m)
        link_ok = link["sinr"] >= self.sinr_threshold
        covered, share = covered_zones(
            position_m, link_ok, self.coverage, c.reward in ("coverage", "marginal"), self.plan_index,
            marginal=c.reward == "marginal",
        )
        s["position_m"] = position_m
        s["distance_m"] = s["distance_m"] + flown_m
        s["steps"] = s["steps"] + 1.0
        s["covered_count"] = s["covered_count"] + covered
        if c.observation == "local":
            s["link_map"] = self._link_map(s["link_map"], position_m, link)
        slot_energy = ec3.slot_energy(flown_m, c.step_length_m, c.ec3_hover_energy)  # [B, K]
        s["energy"] = s["energy"] + slot_energy
        history = self._obs["observation"] if c.observation == "rss" else None
        out = self._slot_outputs(position_m, link, covered, crashed, history)
        self._obs = out
        reward = self._reward(link["sinr"], share, out, crashed, slot_energy, covered)  # [B, K]
        truncated = (s["steps"] >= c.episode_steps)[:, None]  # [B, 1]
        return {**out, "reward": reward.sum(-1, keepdim=True), "agents/reward": reward[..., None], "truncated": truncated}

    # ------------------------------------------------------------- EnvBase API
    def _pack(self, flat: dict[str, torch.Tensor]) -> TensorDictBase:
        B, K = self.num_envs, self.config.num_uavs
        root = {k: v for k, v in flat.items() if not k.startswith("agents/")}
        agents = {k[7:]: v for k, v in flat.items() if k.startswith("agents/")}
        root["agents"] = TensorDict(agents, batch_size=(B, K), device=self.device)
        return TensorDict(root, batch_size=(B,), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            r = tensordict.get("_reset", None)
            if r is None and ("agents", "_reset") in tensordict.keys(True):
                r = tensordict.get(("agents", "_reset")).any(-2)
            mask = None if r is None else r.reshape(self.num_envs)
            start = tensordict.get(("agents", "position_m"), None)  # start positions, when given
            plans = tensordict.get("plan_index", None)  # plans (floorplan="generated"), when given
            return self._pack(self.simulate_reset(mask, start, plans))
        return self._pack(self.simulate_reset(mask))

    def _check_action(self, action: torch.Tensor) -> None:
        c = self.config
        if c.action_mode == "continuous":
            if not action.dtype.is_floating_point or action.shape != (self.num_envs, c.num_uavs, 2):
                raise ValueError(
                    f"('agents', 'action') has dtype {action.dtype} and shape {tuple(action.shape)}: the continuous "
                    f"mode expects a float tensor of shape {(self.num_envs, c.num_uavs, 2)} (direction rad, fraction)"
                )
            bad = ~((action[..., 0] >= -math.pi) & (action[..., 0] <= math.pi) & (action[..., 1] >= 0) & (action[..., 1] <= 1))
            self._raise_if(bad, "('agents', 'action') out of range: direction must lie in [-pi, pi], fraction in [0, 1]")
            return
        if action.dtype.is_floating_point or action.dtype == torch.bool or action.is_complex():
            raise ValueError(f"('agents', 'action') has dtype {action.dtype}: must be an integer tensor")
        if action.shape != (self.num_envs, c.num_uavs):
            raise ValueError(f"('agents', 'action') has shape {tuple(action.shape)}: expected {(self.num_envs, c.num_uavs)}")
        invalid = (action < 0) | (action >= c.num_actions)
        self._raise_if(invalid, f"('agents', 'action') holds a value outside [0, {c.num_actions})", action)

    def _raise_if(self, invalid: torch.Tensor, message: str, action: torch.Tensor | None = None) -> None:
        """ValueError on CPU; on CUDA an asynchronous device assert, so the hot loop never syncs."""
        if invalid.is_cuda:
            torch._assert_async(~invalid.any(), message)
        elif bool(invalid.any()):
            raise ValueError(message if action is None else f"{message}: {action[invalid][0].item()}")

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(("agents", "action"))
        self._check_action(action)
        flat = self.simulate_step(action if self.config.action_mode == "continuous" else action.long())
        truncated = flat.pop("truncated")
        false = torch.zeros_like(truncated)
        agent_shape = (self.num_envs, self.config.num_uavs, 1)
        for key, value in (("done", truncated), ("terminated", false), ("truncated", truncated)):
            flat[key] = value
            flat[f"agents/{key}"] = value[:, None, :].expand(agent_shape).clone()
        return self._pack(flat)

    def _reward(self, sinr, coverage_share, out, crashed, slot_energy, covered) -> torch.Tensor:
        """Per-UAV reward [B, K] for the configured mode (see UAVEnvConfig)."""
        c = self.config
        if c.reward == "drl_ec3":
            team = ec3.jsac_reward(out["fairness"][:, 0], covered, slot_energy, crashed, c.ec3_border_penalty)
            return team[:, None].expand_as(sinr)
        if c.reward == "paper":
            value = c.reward_alpha * sinr
        elif c.reward == "sinr_db":
            value = c.reward_alpha * 10.0 * torch.log10(sinr)
        elif c.reward == "log_rate":
            value = torch.log2(1.0 + sinr)
        elif c.reward == "marginal":  # zones only this UAV covers (0 when unlinked: it covers none)
            return c.coverage_weight * coverage_share / self.zones_per_disk
        else:  # coverage
            value = c.coverage_weight * coverage_share / self.zones_per_disk
        above = sinr > self.sinr_threshold
        return torch.where(above, value, torch.full_like(value, -1.0))


def fresh_episode(td: TensorDictBase) -> torch.Tensor:
    """[B] bool: scenarios at the first slot of an episode (nothing flown and nothing counted yet)."""
    flown = td.get(("agents", "distance_m")).sum(-1)
    return (flown == 0) & (td.get("coverage_score")[..., 0] == 0)
