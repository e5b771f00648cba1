"""Geometry, path loss and the Rician multipath channel (paper eqs. 1-2, docs/design.md)."""

from __future__ import annotations

import math

import torch

SPEED_OF_LIGHT_M_S = 299_792_458.0


def wavelength_m(carrier_hz: float) -> float:
    """Carrier wavelength lambda = c / f in metres."""
    return SPEED_OF_LIGHT_M_S / carrier_hz


def pathloss_db(distance_m: torch.Tensor, carrier_hz: float, exponent: float) -> torch.Tensor:
    """PL(l) = 20 log10(4 pi / lambda) + 10 * exponent * log10(l / 1 m), in dB. Shape kept."""
    fspl_1m_db = 20.0 * math.log10(4.0 * math.pi / wavelength_m(carrier_hz))
    return fspl_1m_db + 10.0 * exponent * torch.log10(distance_m)


def large_scale_gain(distance_m: torch.Tensor, carrier_hz: float, exponent: float) -> torch.Tensor:
    """beta = 10^(-PL/10), linear power gain. Shape kept."""
    return torch.pow(10.0, -0.1 * pathloss_db(distance_m, carrier_hz, exponent))


def noise_power_w(bandwidth_hz: float, noise_figure_db: float) -> float:
    """sigma^2 in watts: -174 dBm/Hz + 10 log10(bandwidth) + noise figure."""
    noise_dbm = -174.0 + 10.0 * math.log10(bandwidth_hz) + noise_figure_db
    return 10.0 ** ((noise_dbm - 30.0) / 10.0)


def bs_geometry(
    uav_xy_m: torch.Tensor,
    bs_xy_m: torch.Tensor,
    broadside_rad: torch.Tensor,
    uav_altitude_m: float,
    bs_height_m: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """3-D distance and azimuth (relative to each BS array's broadside) of every UAV.

    uav_xy_m: [..., K, 2]; bs_xy_m: [NB, 2]; broadside_rad: [NB].
    Returns (distance_m, angle_rad), each [..., NB, K]; angle in (-pi, pi].
    """
    delta = uav_xy_m.unsqueeze(-3) - bs_xy_m[:, None, :]  # [..., NB, K, 2]
    dz = uav_altitude_m - bs_height_m
    distance_m = torch.sqrt((delta * delta).sum(-1) + dz * dz)
    azimuth = torch.atan2(delta[..., 1], delta[..., 0])
    angle = torch.remainder(azimuth - broadside_rad[:, None] + math.pi, 2 * math.pi) - math.pi
    return distance_m, angle


def association(gain: torch.Tensor) -> torch.Tensor:
    """Serving BS of each UAV: the one with the larger large-scale gain. [..., NB, K] -> [..., K] long."""
    if gain.shape[-2] == 2:  # the common case, without a strided argmax
        return (gain[..., 1, :] > gain[..., 0, :]).long()
    return gain.argmax(dim=-2)


def ula_steering(angle_rad: torch.Tensor, num_antennas: int, spacing_wl: float = 0.5) -> torch.Tensor:
    """Unit-norm ULA response a(phi) of paper eq. (2): [...] -> complex [..., Nt].

    a_n = exp(-j 2 pi (d / lambda) n sin(phi)) / sqrt(Nt). Reference implementation (one trig call
    per entry); the channel synthesis below uses a factorised form of the same vector.
    """
    n = torch.arange(num_antennas, device=angle_rad.device, dtype=angle_rad.dtype)
    phase = -2.0 * math.pi * spacing_wl * torch.sin(angle_rad)[..., None] * n
    return torch.polar(torch.full_like(phase, num_antennas**-0.5), phase)


def _uniform(shape, generator, device, dtype) -> torch.Tensor:
    """torch.rand from a Generator, or the draw of an object with ``uniform(shape, dtype)``
    (``envs.streams.ScenarioStreams``: per-scenario streams)."""
    if hasattr(generator, "uniform"):
        return generator.uniform(shape, dtype)
    return torch.rand(shape, generator=generator, device=device, dtype=dtype)


def _normal(shape, generator, device, dtype) -> torch.Tensor:
    """torch.randn from a Generator, or the draw of an object with ``normal(shape, dtype)``."""
    if hasattr(generator, "normal"):
        return generator.normal(shape, dtype)
    return torch.randn(shape, generator=generator, device=device, dtype=dtype)


def rician_paths(
    gain: torch.Tensor,
    angle_rad: torch.Tensor,
    rician_k_db: float,
    num_subpaths: int,
    angular_spread_rad: float,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw one slot's multipath: path 0 is the LoS, paths 1..L the scattered sub-paths.

    gain (beta) and angle_rad: [...]. Returns (coef, angle) of shape [..., 1 + L]: coef is complex
    with coef_0 = sqrt(beta k/(k+1)) e^{j psi}, psi ~ U(-pi, pi), and coef_l = sqrt(beta/((k+1) L)) g_l,
    g_l ~ CN(0, 1); the sub-path angles are phi + Laplacian noise of standard deviation
    ``angular_spread_rad``. With unit-norm steering vectors scaled by sqrt(Nt), E|h|^2 = Nt beta.
    """
    kappa = 10.0 ** (rician_k_db / 10.0)
    shape, dev, dt = gain.shape, gain.device, gain.dtype
    psi = (_uniform(shape, generator, dev, dt) * 2.0 - 1.0) * math.pi
    los = torch.polar(torch.sqrt(gain * (kappa / (kappa + 1.0))), psi)
    g = _normal((*shape, num_subpaths, 2), generator, dev, dt)
    scatter_scale = torch.sqrt(gain * (0.5 / ((kappa + 1.0) * num_subpaths)))[..., None]
    scattered = torch.view_as_complex(g) * scatter_scale  # (g[..., 0], g[..., 1]) as (re, im), no copy
    # Laplacian(0, b) has standard deviation sqrt(2) b: an exponential of scale b with a random sign.
    u = _uniform((*shape, num_subpaths, 2), generator, dev, dt)
    laplace = -torch.log1p(-u[..., 0]) * torch.where(u[..., 1] < 0.5, -1.0, 1.0)
    sub_angle = angle_rad[..., None] + laplace * (angular_spread_rad / math.sqrt(2.0))
    coef = torch.cat([los[..., None], scattered], dim=-1)
    return coef, torch.cat([angle_rad[..., None], sub_angle], dim=-1)


def _split_antennas(num_antennas: int) -> tuple[int, int]:
    """Nt = n_outer * n_inner with n_inner the smallest divisor >= sqrt(Nt)."""
    n_inner = next(d for d in range(math.isqrt(num_antennas - 1) + 1, num_antennas + 1) if num_antennas % d == 0)
    return num_antennas // n_inner, n_inner


def _powers(z: torch.Tensor, n: int) -> torch.Tensor:
    """z^0, z^1, ..., z^(n-1) of complex z [N]: [n, N], by doubling (z^(m + i) = z^m z^i), so that
    only complex products are needed, laid out over the long axis N."""
    out = torch.empty(n, *z.shape, dtype=z.dtype, device=z.device)
    out[0] = 1.0
    step, m = z, 1  # step = z^m
    while m < n:
        k = min(m, n - m)
        torch.mul(out[:k], step, out=out[m : m + k])
        step, m = step * step, m + k
    return out


def path_phasors(angle_rad: torch.Tensor, spacing_wl: float = 0.5) -> torch.Tensor:
    """z_p = exp(j theta_p), theta_p = -2 pi (d/lambda) sin(phi_p): [...] -> complex [...], the
    per-antenna phase step of each path (a(phi)_n = z^n / sqrt(Nt))."""
    theta = (-2.0 * math.pi * spacing_wl) * torch.sin(angle_rad)
    return torch.polar(torch.ones_like(theta), theta)


def channel_from_phasors(coef: torch.Tensor, phasor: torch.Tensor, num_antennas: int) -> torch.Tensor:
    """h_n = sum_p coef_p z_p^n: coef, phasor (``path_phasors``) complex [..., P] -> complex [..., Nt].

    The antenna index n = n_inner * a + c factorises the power, z^n = (z^n_inner)^a z^c: each path
    needs n_outer + n_inner complex products (``_powers``), and the sum over paths is one small
    batched complex matmul [n_outer, P] x [P, n_inner] per channel.
    """
    n_outer, n_inner = _split_antennas(num_antennas)
    z = phasor.reshape(-1)  # [N], N = prod(...) P
    inner = _powers(z, n_inner)  # [n_inner, N]
    outer = _powers(inner[-1] * z, n_outer) * coef.reshape(-1)  # [n_outer, N]: (z^n_inner)^a coef
    h = outer.T.reshape(*phasor.shape, n_outer).transpose(-1, -2) @ inner.T.reshape(*phasor.shape, n_inner)
    return h.reshape(*h.shape[:-2], num_antennas)  # [..., n_outer, n_inner] -> [..., Nt]


def synthesize_channel(
    coef: torch.Tensor, angle_rad: torch.Tensor, num_antennas: int, spacing_wl: float = 0.5
) -> torch.Tensor:
    """h_n = sum_p coef_p exp(-j 2 pi (d/lambda) n sin(phi_p)): [..., P] x2 -> complex [..., Nt].

    Equals sqrt(Nt) * sum_p coef_p a(phi_p). With z_p = exp(j theta_p) (``path_phasors``),
    h_n = sum_p coef_p z_p^n (``channel_from_phasors``): one cos/sin pair per path, then complex
    products only (float32 rounding like the phases n theta they replace).
    """
    return channel_from_phasors(coef, path_phasors(angle_rad, spacing_wl), num_antennas)


def rician_channel(
    gain: torch.Tensor,
    angle_rad: torch.Tensor,
    num_antennas: int,
    rician_k_db: float,
    num_subpaths: int,
    angular_spread_rad: float,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """One slot's Rician channel, redrawn every call: gain, angle [...] -> complex h [..., Nt]."""
    coef, angles = rician_paths(gain, angle_rad, rician_k_db, num_subpaths, angular_spread_rad, generator)
    return synthesize_channel(coef, angles, num_antennas)
