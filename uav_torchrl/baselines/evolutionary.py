"""A breeder genetic algorithm (Muehlenbein and Schlierkamp-Voosen 1993) over the K target positions.

Genome: the K target points (x, y) in metres, one per UAV. Fitness (``placement_fitness``): the
coverage score the placement would earn if each UAV flew a shortest wall-free path to its target
at full speed and covered its target's zones from its arrival on, with the link constraint taken
from the deterministic SINR proxy ``common.los_sinr`` (so fitness is a function of the genes alone
and elitism makes the best fitness non-decreasing). The population of every scenario is evaluated
as one batch [B, P, K]. Operators: truncation selection of the best ``truncation`` fraction,
extended intermediate recombination child = p1 + a (p2 - p1), a ~ U(-d, 1 + d) per gene, and the
breeder mutation x +- r * sum_{i<16} a_i 2^-i with P(a_i = 1) = 1 / 16, r = ``mutation_range`` x
the hall side. The best ``elites`` individuals are carried over unchanged.
"""

from __future__ import annotations

import torch

from uav_torchrl.baselines.common import UNREACHABLE, ZoneGraph, los_sinr, navigate
from uav_torchrl.baselines.policies import BaselinePolicy, fresh_episode
from uav_torchrl.envs import UAVEnvConfig


def placement_fitness(
    genes_m: torch.Tensor,
    start_m: torch.Tensor,
    graph: ZoneGraph,
    config: UAVEnvConfig,
    link_margin_db: float = 3.0,
) -> torch.Tensor:
    """Estimated coverage score of target placements: genes [B, P, K, 2], starts [B, K, 2] -> [B, P].

    Each target is snapped to its zone centre; UAV k arrives after geodesic / step_length slots (if
    it can reach it at all) and from then on covers the zones ``graph.cover`` gives for its zone,
    provided its proxy SINR clears the threshold by ``link_margin_db``. The score is the mean over
    zones of (T - first arrival covering the zone)^+ / T, i.e. F_m / T under that model.
    """
    zone = graph.zone_index(genes_m)  # [B, P, K]
    position = graph.centres_m[zone]
    path_m = graph.geodesic_m(start_m)  # [B, K, M]
    b, p, k = zone.shape
    travel_m = torch.gather(path_m[:, None].expand(b, p, k, -1), -1, zone[..., None])[..., 0]  # [B, P, K]
    arrival = torch.ceil(travel_m / config.step_length_m)
    threshold = 10.0 ** ((config.sinr_threshold_db + link_margin_db) / 10.0)
    ok = (los_sinr(position, config) >= threshold) & (travel_m < 0.5 * UNREACHABLE * graph.zone_m)
    steps = float(config.episode_steps)
    window = graph.cover_window[graph.index(zone)]  # [B, P, K, O] zone indices, M = padding
    m = graph.num_zones
    when = torch.where(ok, arrival, torch.full_like(arrival, steps))[..., None].expand(window.shape)
    first = torch.full((b, p, m + 1), steps, device=genes_m.device, dtype=arrival.dtype)
    first.scatter_reduce_(-1, window.reshape(b, p, -1), when.reshape(b, p, -1), "amin")
    return (steps - first[..., :m]).clamp_min(0.0).mean(-1) / steps


def breeder_mutation(genes: torch.Tensor, rate: float, range_m: float, generator: torch.Generator) -> torch.Tensor:
    """Mutate each gene with probability ``rate`` by +- range_m * sum_{i<16} a_i 2^-i, P(a_i = 1) = 1/16."""
    dev = genes.device
    mutate = torch.rand(genes.shape, generator=generator, device=dev) < rate
    sign = torch.where(torch.rand(genes.shape, generator=generator, device=dev) < 0.5, -1.0, 1.0)
    bits = torch.rand((*genes.shape, 16), generator=generator, device=dev) < (1.0 / 16.0)
    delta = (bits.to(genes.dtype) * torch.pow(2.0, -torch.arange(16, device=dev, dtype=genes.dtype))).sum(-1)
    return genes + mutate * sign * range_m * delta


def evolve_targets(
    start_m: torch.Tensor,
    graph: ZoneGraph,
    config: UAVEnvConfig,
    generator: torch.Generator,
    population: int = 64,
    generations: int = 80,
    truncation: float = 0.25,
    elites: int = 2,
    recombination_d: float = 0.25,
    mutation_range: float = 0.1,
    mutation_rate: float | None = None,
    link_margin_db: float = 3.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Run the breeder GA for B scenarios at once: starts [B, K, 2] -> (best genes [B, K, 2], history).

    history [generations + 1, B]: the best fitness of each generation (index 0: the random initial one).
    """
    if population < 2 or not 0.0 < truncation <= 1.0 or not 0 <= elites < population:
        raise ValueError(f"population={population}, truncation={truncation}, elites={elites}: need population >= 2, "
                         "0 < truncation <= 1 and 0 <= elites < population")
    b, k, _ = start_m.shape
    dev, area = start_m.device, config.area_m
    rate = 1.0 / (2 * k) if mutation_rate is None else mutation_rate
    hi = area * (1.0 - 1e-6)
    genes = torch.rand((b, population, k, 2), generator=generator, device=dev) * hi
    fit = placement_fitness(genes, start_m, graph, config, link_margin_db)
    history = [fit.amax(-1)]
    n_sel = max(2, int(round(truncation * population)))
    n_child = population - elites
    rows = torch.arange(b, device=dev)[:, None]
    for _ in range(generations):
        order = fit.argsort(-1, descending=True)
        parents = genes[rows, order[:, :n_sel]]  # [B, n_sel, K, 2]
        elite_genes, elite_fit = genes[rows, order[:, :elites]], fit[rows, order[:, :elites]]
        i1 = torch.randint(0, n_sel, (b, n_child), generator=generator, device=dev)
        i2 = torch.randint(0, n_sel, (b, n_child), generator=generator, device=dev)
        p1, p2 = parents[rows, i1], parents[rows, i2]
        a = torch.rand(p1.shape, generator=generator, device=dev) * (1 + 2 * recombination_d) - recombination_d
        child = breeder_mutation(p1 + a * (p2 - p1), rate, mutation_range * area, generator).clamp(0.0, hi)
        child_fit = placement_fitness(child, start_m, graph, config, link_margin_db)
        genes = torch.cat([elite_genes, child], 1)
        fit = torch.cat([elite_fit, child_fit], 1)
        history.append(fit.amax(-1))
    best = fit.argmax(-1)
    return genes[torch.arange(b, device=dev), best], torch.stack(history)


class EvolutionaryPolicy(BaselinePolicy):
    """Breeder-GA target placement, then wall-free shortest paths to the targets.

    At the first slot of every episode the GA (``evolve_targets``) plans the targets of all fresh
    scenarios in one batch from the UAVs' start positions; afterwards each UAV flies to its target's
    zone centre and hovers there. ``history`` holds the last run's best fitness per generation.
    """

    def __init__(self, env, seed: int = 0, **ga_options) -> None:
        super().__init__(env)
        self.ga_options = ga_options
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)
        self.targets: torch.Tensor | None = None
        self.history: torch.Tensor | None = None

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def reset(self) -> None:
        self.targets = None

    def act(self, td, position_m):
        b = position_m.shape[0]
        plan = fresh_episode(td)
        if self.targets is None or self.targets.shape[0] != b:
            self.targets = self.graph.zone_index(position_m).clone()
            plan = torch.ones_like(plan)
        graph = self.scenario_graph(td)
        if bool(plan.any()):
            fresh_graph = graph.for_plans(graph.plan[plan]) if graph.stacked else graph
            genes, self.history = evolve_targets(position_m[plan], fresh_graph, self.config, self.generator,
                                                 **self.ga_options)
            self.targets[plan] = self.graph.zone_index(genes)
        return navigate(position_m, self.targets, graph, self.config)
