"""Shared machinery of the baselines: the zone graph and flying to a zone (world/zone_graph.py,
re-exported here), the link map (envs/link_map.py) and a deterministic link proxy (``los_sinr``).

Everything is computed once per floor plan (``ZoneGraph``) or is a batched tensor function over
scenarios [B] and UAVs [K]; nothing loops over scenarios.
"""

from __future__ import annotations

import math

import torch

from uav_torchrl import physics
from uav_torchrl.envs import UAVEnvConfig, base_stations
from uav_torchrl.envs.link_map import zone_link_probability
from uav_torchrl.world.geodesic import UNREACHABLE
from uav_torchrl.world.zone_graph import (
    ZoneGraph, descend, env_zone_graph, move_candidates, navigate, pool_zone_graph, zone_graph,
)

__all__ = ["UNREACHABLE", "ZoneGraph", "descend", "env_zone_graph", "los_sinr", "move_candidates", "navigate",
           "pool_zone_graph", "zone_graph", "zone_link_probability"]


def los_sinr(position_m: torch.Tensor, config: UAVEnvConfig) -> torch.Tensor:
    """Deterministic SINR proxy [..., K] of UAVs at positions [..., K, 2] (no fading draw).

    Large-scale gain, association and power split as in the env; MRT beams with the line-of-sight
    array factor F = |a(phi_k)^H a(phi_j)|^2 = (sin(Nt u / 2) / (Nt sin(u / 2)))^2,
    u = pi (sin phi_k - sin phi_j), plus a floor 1 / ((kappa + 1) Nt) for the scattered power:
    R[k, j] = p_j Nt beta_{b(j),k} (F + floor) (for ZF / RZF the inter-beam F is dropped), and
    SINR_k = R[k, k] / (sum_{j != k} R[k, j] + sigma^2).
    """
    c = config
    bs_xy, broadside = base_stations(c, position_m.device)
    distance_m, angle = physics.bs_geometry(position_m, bs_xy, broadside, c.uav_altitude_m, c.bs_height_m)
    gain = physics.large_scale_gain(distance_m, c.carrier_hz, c.pathloss_exponent)  # [..., NB, K]
    serving = physics.association(gain)  # [..., K]
    power_w = physics.power_allocation_w(serving, c.tx_power_w)  # [..., K]
    k = position_m.shape[-2]
    idx = serving[..., None, :].expand(*serving.shape[:-1], k, k)  # [..., k, j] -> b(j)
    beta_kj = torch.gather(gain.transpose(-1, -2), -1, idx)  # beta_{b(j), k}
    angle_kj = torch.gather(angle.transpose(-1, -2), -1, idx)  # phi_{b(j), k}
    angle_jj = torch.diagonal(angle_kj, dim1=-2, dim2=-1)[..., None, :]  # phi_{b(j), j}
    u = math.pi * (torch.sin(angle_kj) - torch.sin(angle_jj))
    nt = c.num_antennas
    den = nt * torch.sin(u / 2)
    small = den.abs() < 1e-9
    factor = torch.where(small, torch.ones_like(u), (torch.sin(nt * u / 2) / torch.where(small, torch.ones_like(den), den)) ** 2)
    eye = torch.eye(k, dtype=torch.bool, device=position_m.device)
    if c.beamformer != "mrt":
        factor = torch.where(eye, factor, torch.zeros_like(factor))
    kappa = 10.0 ** (c.rician_k_db / 10.0)
    received = power_w[..., None, :] * nt * beta_kj * (factor + 1.0 / ((kappa + 1.0) * nt))
    signal = torch.diagonal(received, dim1=-2, dim2=-1)
    interference = received.sum(-1) - signal
    noise_w = physics.noise_power_w(c.bandwidth_hz, c.noise_figure_db)
    return signal / (interference + noise_w)
