"""The link map of a hall: how likely a UAV at each zone centre keeps its link (the env's own physics)."""

from __future__ import annotations

import torch

from uav_torchrl.world import zone_centres_m


def zone_link_probability(env, draws: int = 8, seed: int = 0) -> torch.Tensor:
    """Monte-Carlo P(SINR >= threshold) [M] for a UAV at each zone centre, the other K - 1 spread out.

    Each draw partitions the zones at random into groups of K; each group is one configuration
    of the env's real radio physics (``env.links``, fresh fading), so every zone is sampled once per
    draw with the other UAVs at uniformly random zone centres. Uses a private generator stream:
    the env's own random state is saved and restored.
    """
    c = env.config
    centres_m = zone_centres_m(c.area_m, c.grid_size).to(env.device)
    m, k = c.num_zones, c.num_uavs
    gen = torch.Generator().manual_seed(seed)
    saved = env._generator.get_state()
    env._generator.manual_seed(seed + 1)
    groups = -(-m // k)
    orders = []
    for _ in range(draws):
        perm = torch.randperm(m, generator=gen)
        pad = torch.randint(0, m, (groups * k - m,), generator=gen)
        orders.append(torch.cat([perm, pad]).reshape(groups, k))
    zones = torch.cat(orders).to(env.device)  # [draws * groups, K]
    try:
        sinr = env.links(centres_m[zones])["sinr"]
    finally:
        env._generator.set_state(saved)
    ok = (sinr >= env.sinr_threshold).float().reshape(-1)
    count = torch.zeros(m, device=env.device).index_add_(0, zones.reshape(-1), torch.ones_like(ok))
    hits = torch.zeros(m, device=env.device).index_add_(0, zones.reshape(-1), ok)
    return hits / count.clamp_min(1.0)
