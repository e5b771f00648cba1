"""The team navigator's networks: the UAVs see each other and point at where to go.

Inputs are the team observation of ``envs.goals`` (one hall per scenario, one token per UAV):
    team_map  [.., 13, G, G]  -> 2 convolutions (3x3) -> the features of every zone; gathered at the
                                 C target cells and joined with team_cells [.., C, 3] -> cell tokens [.., C, D]
    team_obs  [.., K, 12]     -> MLP -> UAV tokens [.., K, D]
    UAV tokens: self-attention over the team, cross-attention to the cell tokens, self-attention again
    logits [.., K, C + 1]: pointer logits (UAV query . cell key / sqrt(D)) plus a learned function of
                           the flight time to the cell, the time left and whether it is the UAV's
                           current goal (keeping a goal is easy to express); the last entry, stay,
                           from the UAV token.
Nothing depends on K, on the floor plan or on G (a checkpoint runs at any team size and hall);
the network is permutation-equivariant in the UAVs except through the decoding rank, an input.
``TeamCritic`` shares the encoder's shape (its own weights) and gives each UAV a value [.., K, 1] from
its token, the pooled team and the hall (a centralised critic).

``ExclusiveCategorical`` decodes the UAVs one after another in the order of their rank (MAT-style):
a cell taken by an earlier UAV is masked for the later ones (stay is never taken), so two UAVs in
one spot are sent to different cells, and each later UAV's cells lose value by how much their
coverage disks overlap the cells already taken (a learned repulsion per UAV). Its log-probability of a joint goal is computed for all UAVs
at once (the cells taken before each UAV follow from the goals and the ranks).
"""

from __future__ import annotations

import math
from functools import partial

import torch
from torch import distributions as D
from torch import nn

from tensordict.nn import TensorDictModule
from torchrl.modules import ProbabilisticActor, ValueOperator

from uav_torchrl.envs.goals import CELL_FEATURES, GOAL_KEY, MAP_CHANNELS, RADIUS_SCALE, UAV_FEATURES, target_zones

__all__ = ["TeamEncoder", "TeamActor", "TeamCritic", "ExclusiveCategorical"]


class _CrossBlock(nn.Module):
    """Pre-norm cross-attention from queries [N, K, D] to memory [N, C, D], then a feed-forward layer."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm_q, self.norm_m, self.norm_ff = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(dim, 2 * dim), nn.ReLU(), nn.Linear(2 * dim, dim))

    def forward(self, query: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        mem = self.norm_m(memory)
        query = query + self.attn(self.norm_q(query), mem, mem, need_weights=False)[0]
        return query + self.ff(self.norm_ff(query))


def _self_block(dim: int, heads: int) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(dim, heads, 2 * dim, dropout=0.0, batch_first=True, norm_first=True)


class TeamEncoder(nn.Module):
    """UAV tokens [N, K, D] and cell tokens [N, C, D] from the team observation (module docstring).

    attention=False drops the self- and cross-attention (each UAV sees only its own token and the
    cells through the pointer): the ablation without team attention.
    """

    def __init__(self, dim: int = 64, heads: int = 4, conv_channels: int = 16, cell_stride: int = 2,
                 attention: bool = True) -> None:
        super().__init__()
        self.cell_stride, self.attention = int(cell_stride), bool(attention)
        c = conv_channels
        self.conv = nn.Sequential(
            nn.Conv2d(MAP_CHANNELS, c, 3, padding=1), nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1), nn.ReLU(),
        )
        self.cell_in = nn.Sequential(nn.Linear(c + CELL_FEATURES, dim), nn.ReLU(), nn.Linear(dim, dim))
        self.uav_in = nn.Sequential(nn.Linear(UAV_FEATURES, dim), nn.ReLU(), nn.Linear(dim, dim))
        if self.attention:
            self.team1 = _self_block(dim, heads)
            self.cross = _CrossBlock(dim, heads)
            self.team2 = _self_block(dim, heads)

    def forward(self, team_map, team_cells, team_obs) -> tuple[torch.Tensor, torch.Tensor]:
        lead = team_obs.shape[:-2]
        n = lead.numel()
        g = team_map.shape[-1]
        zone_features = self.conv(team_map.reshape(n, *team_map.shape[-3:])).flatten(2)  # [N, c, M]
        cells = target_zones(g, self.cell_stride).to(team_map.device)
        cell = torch.cat([zone_features[..., cells].transpose(1, 2), team_cells.reshape(n, *team_cells.shape[-2:])], -1)
        cell = self.cell_in(cell)  # [N, C, D]
        uav = self.uav_in(team_obs.reshape(n, *team_obs.shape[-2:]))  # [N, K, D]
        if self.attention:
            uav = self.team2(self.cross(self.team1(uav), cell))
        return uav.reshape(*lead, *uav.shape[-2:]), cell.reshape(*lead, *cell.shape[-2:])


def disk_overlap(cell_xy: torch.Tensor, radius: float) -> torch.Tensor:
    """Share of a coverage disk of ``radius`` that a disk of the same radius at another cell covers
    too (the lens area / the disk area, walls ignored): cell_xy [C, 2] -> [C, C], 1 on the diagonal."""
    d = torch.cdist(cell_xy, cell_xy)
    x = (d / (2.0 * radius)).clamp(max=1.0)
    return (2.0 / math.pi) * (torch.acos(x) - x * torch.sqrt((1.0 - x * x).clamp_min(0.0)))


class TeamActor(nn.Module):
    """Goal logits [.., K, C + 1] (-inf where goal_mask [.., K, C + 1] forbids); each UAV's repulsion
    [.., K, 1] >= 0 (how much a cell's logit drops per unit of its disk's overlap with the cells the
    UAVs before it took; ``kernel()`` gives that overlap) and gain weight [.., K, 1] >= 0 (how much
    it rises per unit of coverage gain); the arrival time at each cell [.., K, C] (share of the
    episode). ``ExclusiveCategorical`` combines them while it decodes."""

    def __init__(self, dim: int = 64, heads: int = 4, conv_channels: int = 16, cell_stride: int = 2,
                 attention: bool = True, gain_init: float = 30.0) -> None:
        super().__init__()
        self.encoder = TeamEncoder(dim, heads, conv_channels, cell_stride, attention)
        self.query, self.key = nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.time = nn.Sequential(nn.Linear(4, 16), nn.ReLU(), nn.Linear(16, 1))  # travel, time left, t / T, current goal
        self.stay = nn.Linear(dim, 1)
        self.keep_stay = nn.Parameter(torch.zeros(1))  # the stay logit's bonus while staying
        self.repulsion = nn.Linear(dim, 1)
        self.gain = nn.Linear(dim, 1)  # the weight of the coverage gain (ExclusiveCategorical), gain_init at the start
        nn.init.zeros_(self.gain.weight)
        nn.init.constant_(self.gain.bias, float(gain_init))  # softplus(x) = x for x >> 1
        self.scale = dim**-0.5
        self._kernel_key, self._kernel = None, None

    def forward(self, team_map, team_cells, team_obs, travel, goal_mask, current_goal) -> tuple[torch.Tensor, ...]:
        uav, cell = self.encoder(team_map, team_cells, team_obs)
        pointer = torch.einsum("...kd,...cd->...kc", self.query(uav), self.key(cell)) * self.scale  # [.., K, C]
        t_frac = team_obs[..., 4:5].expand_as(travel)  # t / T
        left = (1.0 - t_frac - travel).clamp_min(0.0)  # share of the episode left after arriving
        current = nn.functional.one_hot(current_goal, travel.shape[-1] + 1).to(travel)  # [.., K, C + 1]
        pointer = pointer + self.time(torch.stack([travel, left, t_frac, current[..., :-1]], -1)).squeeze(-1)
        stay = self.stay(uav) + self.keep_stay * current[..., -1:]
        logits = torch.cat([pointer, stay], -1).masked_fill(~goal_mask, float("-inf"))
        self._remember_kernel(team_map.shape[-1], float(team_obs.reshape(-1, team_obs.shape[-1])[0, 11]) * RADIUS_SCALE)
        arrival = (t_frac + travel).detach()  # when the UAV would reach each cell, as a share of the episode
        return (logits, nn.functional.softplus(self.repulsion(uav)), nn.functional.softplus(self.gain(uav)),
                arrival)

    def _remember_kernel(self, grid_size: int, radius_zones: float) -> None:
        key = (grid_size, round(radius_zones, 6))
        if key != self._kernel_key:
            zones = target_zones(grid_size, self.encoder.cell_stride)
            xy = torch.stack([zones % grid_size, zones // grid_size], -1).float()
            self._kernel_key, self._kernel = key, disk_overlap(xy, radius_zones)

    def kernel(self) -> torch.Tensor:
        """The disk overlap [C, C] between the target cells of the last forward's hall and range."""
        return self._kernel


class TeamCritic(nn.Module):
    """Each UAV's value [.., K, 1], centralised: from its token, the pooled team and the whole hall."""

    def __init__(self, dim: int = 64, heads: int = 4, conv_channels: int = 16, cell_stride: int = 2,
                 attention: bool = True) -> None:
        super().__init__()
        self.encoder = TeamEncoder(dim, heads, conv_channels, cell_stride, attention)
        self.head = nn.Sequential(nn.Linear(4 * dim + 1, dim), nn.ReLU(), nn.Linear(dim, 1))

    def forward(self, team_map, team_cells, team_obs) -> torch.Tensor:
        uav, cell = self.encoder(team_map, team_cells, team_obs)
        k = uav.shape[-2]
        pooled = torch.cat([uav.mean(-2), uav.amax(-2), cell.mean(-2)], -1)[..., None, :].expand(*uav.shape[:-2], k, -1)
        return self.head(torch.cat([uav, pooled, team_obs[..., 4:5]], -1))


class ExclusiveCategorical(D.Distribution):
    """Joint goals of a team, decoded one UAV after another by rank; taken cells masked for later UAVs.

    logits [.., K, C + 1] (-inf where not allowed; the last entry, stay, always allowed), rank [.., K]
    (lower first). Optional, each about the cells the UAVs before a UAV took:
    - ``repulsion`` [.., K, 1] and ``kernel`` (a callable returning the cells' overlap [C, C]): a
      cell's logit drops by repulsion x its summed overlap with the taken cells;
    - ``gain_weight`` [.., K, 1], ``arrival`` [.., K, C] (when the UAV would reach each cell, share
      of the episode) and ``window`` [.., C, O] (the zones covered from each cell, -1 = padding): a
      cell's logit rises by gain_weight x its coverage gain, the mean over its zones of how much
      earlier the zone gets covered than by the taken cells (the end of the episode if none), times
      the cell's link probability (``cells`` [.., C, 3]: team_cells, whose last feature it is):
      the breeder GA's placement fitness, one UAV at a time, as the MILP planner weighs it;
    - ``current_goal`` [.., K] long (kept goals, with the gain): the zones that the UAVs decoded
      after a UAV will cover flying their current goals count as covered for it too, so each
      decision is one pass of coordinate ascent on the team's placement.
    ``log_prob(goal [.., K])`` -> [.., K]: each UAV's log-probability given the UAVs before it; their
    sum is the joint one (``conditional_logits`` gives the logits it normalises). ``sample()`` draws,
    ``mode`` (= ``deterministic_sample``) takes each UAV's best cell in turn, ``epsilon_greedy`` mixes in
    uniform picks.
    """

    arg_constraints: dict = {}
    has_rsample = False

    def __init__(self, logits: torch.Tensor, rank: torch.Tensor, repulsion: torch.Tensor | None = None,
                 gain_weight: torch.Tensor | None = None, arrival: torch.Tensor | None = None,
                 window: torch.Tensor | None = None, cells: torch.Tensor | None = None, kernel=None,
                 current_goal: torch.Tensor | None = None, validate_args: bool | None = None) -> None:
        self.logits, self.rank, self.repulsion = logits, rank, repulsion
        self.current_goal = current_goal
        self.overlap = None if repulsion is None or kernel is None else kernel().to(logits)
        self.gain_weight, self.arrival = gain_weight, arrival
        # the cells' link probability [.., 1, C] (team_cells [.., C, 3]'s last feature): the gain is an expectation
        self.link = None if cells is None else cells[..., 2][..., None, :]
        self.window = None
        if window is not None and gain_weight is not None:  # padding (-1) -> a dummy zone at the end, always 0
            window = window.long()
            self.num_zones = int(window.max()) + 2
            self.window = torch.where(window < 0, self.num_zones - 1, window)
        super().__init__(batch_shape=logits.shape[:-1], validate_args=False)

    def _gain(self, first: torch.Tensor, arrival: torch.Tensor) -> torch.Tensor:
        """Coverage gains [.., C] (or [.., K, C]) of one UAV (of every UAV) arriving at the cells at
        ``arrival`` [.., C] ([.., K, C]), given the zones' first coverage ``first`` [.., Z] ([.., K, Z];
        its last, dummy entry 0: the padding) and window [.., C, O]."""
        per_uav = first.dim() > self.window.dim() - 1
        window = self.window.flatten(-2)  # [.., C O]
        if per_uav:
            window = window.unsqueeze(-2).expand(*first.shape[:-1], -1)
        zones = first.gather(-1, window).reshape(*arrival.shape, -1)  # [.., (K,) C, O]
        gain = (zones - arrival[..., None]).clamp_min(0.0).mean(-1)
        if self.link is None:
            return gain
        return gain * (self.link if per_uav else self.link[..., 0, :])

    def _adjusted(self, taken: torch.Tensor, logits: torch.Tensor, repulsion, gain=None, gain_weight=None,
                  overlap=None) -> torch.Tensor:
        """logits [.., C + 1] after the cells in ``taken`` [.., C + 1] (float 0 / 1) were chosen;
        ``overlap`` [.., C]: their summed disk overlap with each cell, if already known."""
        cells = logits[..., :-1]
        if self.overlap is not None:
            if overlap is None:
                overlap = taken[..., :-1] @ self.overlap
            cells = cells - repulsion * overlap  # [.., C]
        if gain is not None:
            cells = cells + gain_weight * gain
        return torch.cat([cells, logits[..., -1:]], -1).masked_fill(taken > 0, float("-inf"))

    def _own_first(self, goal: torch.Tensor, arrival: torch.Tensor | None = None,
                   before: torch.Tensor | None = None) -> torch.Tensor:
        """[.., K, Z]: when each UAV would first cover each zone flying to goal [.., K] (share of the
        episode; 1 where it does not: stay, or a zone outside its cell's window; the dummy entry too).
        arrival [.., K, C]: the UAVs' arrival times (default: the distribution's); before [.., Z]: a
        first coverage to lower instead of 1 everywhere (the decoder's running one, with K = 1)."""
        arrival = self.arrival if arrival is None else arrival
        n_cells = self.logits.shape[-1] - 1
        stay = goal >= n_cells
        cell = goal.clamp_max(n_cells - 1)
        a = torch.where(stay, torch.ones_like(cell, dtype=arrival.dtype),
                        arrival.gather(-1, cell[..., None]).squeeze(-1))  # [.., K]
        win = self.window[..., None, :, :].expand(*cell.shape, *self.window.shape[-2:])  # [.., K, C, O]
        win = win.gather(-2, cell[..., None, None].expand(*cell.shape, 1, win.shape[-1])).squeeze(-2)  # [.., K, O]
        own = torch.ones(*cell.shape, self.num_zones, dtype=a.dtype, device=a.device) if before is None else before[..., None, :]
        return own.scatter_reduce(-1, win, a[..., None].expand_as(win).contiguous(), "amin")  # [.., K, Z]

    def _kept_after(self, order: torch.Tensor) -> torch.Tensor | None:
        """[.., K, Z] in rank order: each zone's first coverage by the current goals of the UAVs decoded
        after each UAV (they keep flying them until they decide), 1 where none; None without current goals."""
        if self.current_goal is None:
            return None
        own = self._own_first(self.current_goal)
        ranked = own.gather(-2, order[..., None].expand_as(own))
        after = ranked.flip(-2).cummin(-2).values.flip(-2)  # after[i] = min over j >= i
        return torch.cat([after[..., 1:, :], torch.ones_like(after[..., :1, :])], -2)

    def _first_before(self, goal: torch.Tensor) -> torch.Tensor:
        """[.., K, Z]: each zone's first coverage (share of the episode) by the UAVs decoded before
        each UAV (and, with current goals, the goals that the UAVs after it keep), 1 where none covers
        it; the last, dummy entry (the padding) is 0."""
        own = self._own_first(goal)
        order = self.rank.argsort(-1)
        idx = order[..., None].expand_as(own)
        ranked = own.gather(-2, idx).cummin(-2).values  # the first coverage after each UAV in rank order
        before = torch.cat([torch.ones_like(ranked[..., :1, :]), ranked[..., :-1, :]], -2)
        kept = self._kept_after(order)
        if kept is not None:
            before = torch.minimum(before, kept)
        first = torch.empty_like(before).scatter_(-2, idx, before)
        first[..., -1] = 0.0
        return first

    def _taken_before(self, goal: torch.Tensor) -> torch.Tensor:
        """[.., K, C + 1] float 0 / 1: the cells the UAVs decoded before each UAV chose (stay excluded)."""
        n = self.logits.shape[-1]
        chosen = torch.nn.functional.one_hot(goal, n).to(self.logits.dtype)
        chosen[..., -1] = 0.0
        before = (self.rank[..., None, :] < self.rank[..., :, None]).to(self.logits.dtype)  # [.., k, j]: j before k
        return (before @ chosen).clamp_max(1.0)

    def conditional_logits(self, value: torch.Tensor) -> torch.Tensor:
        """[.., K, C + 1]: each UAV's logits given the goals ``value`` [.., K] of the UAVs decoded before
        it (the cells they took masked, the gain and repulsion they cause), as the decoding sees them."""
        value = value.long()
        gain = None if self.window is None else self._gain(self._first_before(value), self.arrival)  # [.., K, C]
        return self._adjusted(self._taken_before(value), self.logits, self.repulsion, gain, self.gain_weight)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        value = value.long()
        return torch.log_softmax(self.conditional_logits(value), -1).gather(-1, value[..., None]).squeeze(-1)

    def _decode(self, greedy: bool, epsilon: float = 0.0, with_logits: bool = False, temperature: float = 1.0,
                generator: torch.Generator | None = None):
        logits = self.logits
        k, n = logits.shape[-2], logits.shape[-1]
        order = self.rank.argsort(-1)  # [.., K]
        in_order = lambda t: None if t is None else t.gather(-2, order[..., None].expand(*order.shape, t.shape[-1]))  # noqa: E731
        rows, repulsion, weight, arrival = (in_order(t) for t in (logits, self.repulsion, self.gain_weight, self.arrival))
        taken = torch.zeros(*logits.shape[:-2], n, dtype=logits.dtype, device=logits.device)
        picks, picked = [], []
        first, kept = None, None
        pressure = None if self.overlap is None else torch.zeros_like(logits[..., 0, :-1])  # [.., C]
        if self.window is not None:
            first = torch.ones(*logits.shape[:-2], self.num_zones, dtype=logits.dtype, device=logits.device)
            first[..., -1] = 0.0
            kept = self._kept_after(order)
        for i in range(k):
            seen = first if kept is None else torch.minimum(first, kept[..., i, :])
            gain = None if first is None else self._gain(seen, arrival[..., i, :])
            row = self._adjusted(taken, rows[..., i, :], None if repulsion is None else repulsion[..., i, :], gain,
                                 None if weight is None else weight[..., i, :], pressure)
            if greedy:
                pick = row.argmax(-1)
            elif generator is not None:  # Gumbel-max from the given stream: reproducible draws
                u = torch.rand(row.shape, generator=generator, device=row.device).clamp_min(1e-20)
                pick = (row / temperature - torch.log(-torch.log(u))).argmax(-1)
            else:
                pick = D.Categorical(logits=row if temperature == 1.0 else row / temperature).sample()
            if epsilon > 0:  # a uniform draw among the cells still open to this UAV
                uniform = D.Categorical(logits=torch.zeros_like(row).masked_fill(row == float("-inf"), float("-inf")))
                pick = torch.where(torch.rand(pick.shape, device=pick.device) < epsilon, uniform.sample(), pick)
            picks.append(pick)
            picked.append(row.gather(-1, pick[..., None]).squeeze(-1))
            taken.scatter_(-1, pick[..., None], 1.0)
            taken[..., -1] = 0.0
            if pressure is not None:  # taken @ overlap, one row at a time
                pressure = pressure + self.overlap[pick.clamp_max(n - 2)] * (pick < n - 1)[..., None]
            if first is not None:  # the zones of the picked cell are covered from the UAV's arrival on
                first = self._own_first(pick[..., None], arrival[..., i : i + 1, :], first)[..., 0, :]
                first[..., -1] = 0.0
        goal = torch.empty_like(order).scatter_(-1, order, torch.stack(picks, -1))
        if not with_logits:
            return goal
        return goal, torch.empty_like(rows[..., 0]).scatter_(-1, order, torch.stack(picked, -1))

    def greedy_with_logits(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``mode`` [.., K] and each UAV's logit of its goal [.., K] given the UAVs before it (the max
        of its ``conditional_logits(mode)``), in one decoding pass."""
        return self._decode(greedy=True, with_logits=True)

    def sample(self, sample_shape=torch.Size()) -> torch.Tensor:
        if sample_shape != torch.Size():
            raise ValueError("ExclusiveCategorical draws one joint goal at a time")
        return self._decode(greedy=False)

    def sample_tempered(self, temperature: float, generator: torch.Generator | None = None) -> torch.Tensor:
        """A draw [.., K] where each UAV, in turn, samples from its conditional logits / ``temperature``
        (0.1: close to greedy; the search's candidates), from ``generator`` when given (Gumbel-max)."""
        if not temperature > 0:
            raise ValueError(f"temperature={temperature!r}: must be > 0")
        return self._decode(greedy=False, temperature=float(temperature), generator=generator)

    def epsilon_greedy(self, epsilon: float) -> torch.Tensor:
        """The greedy decoding where each UAV, in turn and with probability ``epsilon``, takes a uniform
        draw among its allowed cells not taken before it (the DQN's exploration): goals [.., K]."""
        return self._decode(greedy=True, epsilon=float(epsilon))

    @property
    def mode(self) -> torch.Tensor:
        return self._decode(greedy=True)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode

    def entropy(self) -> torch.Tensor:
        """Each UAV's entropy before exclusion [.., K] (an upper bound of its entropy given the others)."""
        p_log = torch.log_softmax(self.logits, -1)
        return -(p_log.exp() * p_log.nan_to_num(neginf=0.0)).sum(-1)


# ------------------------------------------------------------------ builders
ACTOR_KEYS = ["team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask"),
              ("agents", "current_goal")]
CRITIC_KEYS = ["team_map", "team_cells", ("agents", "team_obs")]
LOG_PROB_KEY = ("agents", "goal_log_prob")
# the team network's settings at the shipped values (configs/model/team.yaml); a checkpoint saved
# before a field existed ran with the value here (gain_init)
TEAM_DEFAULTS = {"decision_every": 10, "cell_stride": 1, "dim": 64, "heads": 4, "conv_channels": 16,
                 "attention": True, "repulsion": True, "gain": True, "kept_goals": True, "gain_init": 30.0}
def team_settings(model_cfg: dict) -> dict:
    """The team model's settings (configs/model/team.yaml) with their defaults."""
    return {k: model_cfg.get(k, v) for k, v in TEAM_DEFAULTS.items()}


def make_team_actor(settings: dict, log_prob: bool = True) -> ProbabilisticActor:
    """The goal policy: TeamActor logits -> ExclusiveCategorical -> ("agents", "goal") and its log-prob."""
    net = TeamActor(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                    settings["attention"], settings["gain_init"])
    module = TensorDictModule(net, in_keys=ACTOR_KEYS, out_keys=[("agents", "goal_logits"), ("agents", "repulsion"),
                                                                ("agents", "gain_weight"), ("agents", "arrival")])
    dist_keys = {"logits": ("agents", "goal_logits"), "rank": ("agents", "rank"), "repulsion": ("agents", "repulsion")}
    if settings["gain"]:
        dist_keys.update(gain_weight=("agents", "gain_weight"), arrival=("agents", "arrival"), window="team_window",
                         cells="team_cells")
        if settings["kept_goals"]:
            dist_keys.update(current_goal=("agents", "current_goal"))
    return ProbabilisticActor(
        module, in_keys=dist_keys, out_keys=[GOAL_KEY],
        distribution_class=partial(ExclusiveCategorical, kernel=net.kernel if settings["repulsion"] else None),
        return_log_prob=log_prob,
        log_prob_key=LOG_PROB_KEY,
    )


def fresh_team_actor(settings: dict, seed: int, log_prob: bool = True) -> ProbabilisticActor:
    """make_team_actor with the weights that torch.manual_seed(seed) gives (torch's global random
    state is left as it was): the initialisation of a run seeded ``seed``."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return make_team_actor(settings, log_prob)


def make_team_critic(settings: dict) -> ValueOperator:
    net = TeamCritic(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                     settings["attention"])
    return ValueOperator(net, in_keys=CRITIC_KEYS, out_keys=[("agents", "state_value")])
