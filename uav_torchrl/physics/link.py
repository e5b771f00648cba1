"""Precoders, received-power matrix, SINR and RSS (paper eq. 4 plus inter-cell terms).

All precoders are unit norm with perfect CSI. Each is expressed through the per-BS Gram matrix
G[b, k, j] = h_{b,k}^H h_{b,j}, so no precoding vector is ever materialised:
the received-power matrix only needs Y[b, k, j] = h_{b,k}^H w_j.
"""

from __future__ import annotations

import torch

RSS_LOW_DBM = -120.0
RSS_HIGH_DBM = -40.0
BEAMFORMERS = ("mrt", "zf", "rzf")


def w_to_dbm(power_w: torch.Tensor) -> torch.Tensor:
    return 10.0 * torch.log10(power_w) + 30.0


def dbm_to_w(power_dbm: torch.Tensor) -> torch.Tensor:
    return torch.pow(10.0, (power_dbm - 30.0) / 10.0)


def gram_matrices(h: torch.Tensor) -> torch.Tensor:
    """G[..., b, k, j] = h_{b,k}^H h_{b,j}: complex [..., NB, K, Nt] -> complex [..., NB, K, K]."""
    return h.conj() @ h.transpose(-1, -2)


def power_allocation_w(serving: torch.Tensor, tx_power_w: float) -> torch.Tensor:
    """Each BS splits tx_power_w equally over the UAVs it serves: serving [..., K] -> p_w [..., K]."""
    same_bs = (serving.unsqueeze(-1) == serving.unsqueeze(-2)).sum(-1)  # UAVs sharing each UAV's BS, [..., K]
    return tx_power_w / same_bs.to(torch.get_default_dtype())


def precoded_gains(
    gram: torch.Tensor, serving: torch.Tensor, beamformer: str, regularisation: torch.Tensor | float = 0.0
) -> torch.Tensor:
    """Y[..., b, k, j] = h_{b,k}^H w_j with w_j the unit-norm precoder BS b would use for UAV j.

    gram: [..., NB, K, K]; serving: [..., K]. Only b = serving[j] is physical; other entries are 0
    for ZF/RZF and harmless for MRT. MRT: w_j = h_{b,j} / |h_{b,j}|. ZF / RZF over the UAVs that
    BS b serves, S_b: W = A^H (A A^H + alpha I)^-1 with A the rows h_{b,k}^H, k in S_b, then each
    column normalised. ``regularisation`` (alpha, RZF only) broadcasts against [..., NB, K]. ZF
    inverts the normalised Gram matrix with a machine-epsilon loading (sqrt(eps) if that is still
    singular, e.g. for UAVs on the same spot), so it never returns NaN.
    """
    if beamformer == "mrt":
        diag = torch.diagonal(gram, dim1=-2, dim2=-1).real  # |h_{b,j}|^2, [..., NB, K]
        return gram * torch.rsqrt(diag.clamp_min(torch.finfo(diag.dtype).tiny)).unsqueeze(-2)
    if beamformer not in ("zf", "rzf"):
        raise ValueError(f"beamformer={beamformer!r}: allowed values are {BEAMFORMERS}")
    num_bs = gram.shape[-3]
    bs_index = torch.arange(num_bs, device=gram.device)
    member = (serving.unsqueeze(-2) == bs_index[:, None]).to(gram.real.dtype)  # [..., NB, K]
    pair = member.unsqueeze(-1) * member.unsqueeze(-2)  # [..., NB, K, K]
    if beamformer == "zf":
        # invert the correlation matrix D^-1/2 G D^-1/2 (the ZF directions do not depend on the
        # row scaling), loaded by machine epsilon so co-located UAVs give no NaN
        scale = torch.rsqrt(torch.diagonal(gram, dim1=-2, dim2=-1).real.clamp_min(torch.finfo(member.dtype).tiny))
        scale = scale * member + (1.0 - member)
        outer = scale.unsqueeze(-1) * scale.unsqueeze(-2)
        correlation = gram * outer * pair + torch.diag_embed(1.0 - member)
        eps = torch.finfo(member.dtype).eps
        q, info = torch.linalg.inv_ex(correlation + torch.diag_embed(member * eps))
        if bool((info != 0).any()):  # numerically singular (UAVs on the same spot): load by sqrt(eps)
            q = torch.linalg.inv(correlation + torch.diag_embed(member * eps**0.5))
        q = q * outer * pair
    else:
        # Gram restricted to S_b, with identity rows/columns elsewhere so the solve stays batched
        restricted = gram * pair + torch.diag_embed((1.0 - member) + member * regularisation)
        q = torch.linalg.inv(restricted) * pair  # (G_SS + alpha I)^-1 embedded, zero outside S_b x S_b
    y = gram @ q  # [..., NB, K, K]: h_{b,k}^H (unnormalised w_j)
    norm_sq = (q.conj() * y).sum(-2).real  # |w_j|^2 = (Q^H G Q)_jj
    return y * torch.rsqrt(norm_sq.clamp_min(torch.finfo(norm_sq.dtype).tiny)).unsqueeze(-2) * member.unsqueeze(-2)


def received_power_matrix_w(precoded: torch.Tensor, serving: torch.Tensor, power_w: torch.Tensor) -> torch.Tensor:
    """R[..., k, j] = p_j |h_{b(j),k}^H w_j|^2 in watts: what UAV k receives of beam j.

    precoded: [..., NB, K, K] (from ``precoded_gains``); serving, power_w: [..., K].
    """
    gain_sq = precoded.real.square() + precoded.imag.square()  # [..., NB, K, K]
    index = serving.unsqueeze(-2).unsqueeze(-3).expand(*gain_sq.shape[:-3], 1, *gain_sq.shape[-2:])
    return torch.gather(gain_sq, -3, index).squeeze(-3) * power_w.unsqueeze(-2)


def served_width(serving: torch.Tensor, num_bs: int) -> int:
    """The most UAVs any BS serves in the batch (serving [..., K] long): the column count
    ``served_gram`` needs. A host sync: on CUDA K is returned instead (no saving, no sync)."""
    if serving.is_cuda:
        return serving.shape[-1]
    return int(torch.nn.functional.one_hot(serving, num_bs).sum(-2).max())


def served_columns(serving: torch.Tensor, num_bs: int, width: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Which channels ``served_gram`` multiplies, as flat indices: serving [N, K] long -> (rows
    [N NB width], the rows of h.reshape(-1, Nt) that BS b of scenario n multiplies its K channels
    with, its own UAVs among them; slots [N K], the row of part.reshape(-1, K) that holds UAV j's
    column). width >= the most UAVs one BS serves (default ``served_width``). Scenarios n0..n1 of
    a batch are rows[n0 NB width : n1 NB width] - n0 NB K and slots[n0 K : n1 K] - n0 NB width."""
    n, k = serving.shape
    dev = serving.device
    width = served_width(serving, num_bs) if width is None else width
    order = torch.argsort(serving, dim=-1, stable=True)  # [N, K]: the UAVs of BS 0 first, then BS 1, ...
    count = torch.nn.functional.one_hot(serving, num_bs).sum(-2)  # [N, NB]
    start = (torch.cumsum(count, -1) - count).clamp(max=k - width)  # each BS's window of the order
    window = start[..., None] + torch.arange(width, device=dev)  # [N, NB, width]
    cols = torch.gather(order, -1, window.flatten(-2)).unflatten(-1, (num_bs, width))
    rows = cols + torch.arange(n * num_bs, device=dev).reshape(n, num_bs, 1) * k
    rank = torch.argsort(order, dim=-1)  # position of each UAV in the order
    slots = serving * width + rank - torch.gather(start, -1, serving) + torch.arange(n, device=dev)[:, None] * (num_bs * width)
    return rows.reshape(-1), slots.reshape(-1)


def served_gram(h: torch.Tensor, serving: torch.Tensor, columns: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """The served columns of each BS's Gram: S[n, k, j] = h_{s(j),k}^H h_{s(j),j}, s = serving.

    h: complex [N, NB, K, Nt]; serving: [N, K] long -> complex [N, K, K]. Each BS multiplies its K
    channels with only ``width`` of them (``served_columns``, computed here unless given): K x width
    inner products per BS instead of the K x K of ``gram_matrices``.
    """
    n, num_bs, k, nt = h.shape
    rows, slots = served_columns(serving, num_bs) if columns is None else columns
    chosen = h.reshape(-1, nt).index_select(0, rows).reshape(n, num_bs, -1, nt)  # [N, NB, width, Nt]
    part = chosen @ h.conj().transpose(-1, -2)  # [N, NB, width, K]: row (b, i) = (h_{b,k}^H h_{b,cols_i})_k
    served_t = part.reshape(-1, k).index_select(0, slots)  # row j: column j of S
    return served_t.reshape(n, k, k).transpose(-1, -2)


def served_precoded_gains(
    gram_served: torch.Tensor, serving: torch.Tensor, beamformer: str, regularisation: torch.Tensor | float = 0.0
) -> torch.Tensor:
    """Y[..., k, j] = h_{s(j),k}^H w_j, w_j the unit-norm precoder of UAV j at its BS s(j): what
    ``precoded_gains`` gives at b = s(j), from the served columns ``served_gram`` [..., K, K].

    ZF / RZF: the BSs' restricted Gram matrices are disjoint blocks of one K x K matrix (UAV pairs
    of the same BS), so one inverse per scenario serves all BSs. ``regularisation`` (alpha, RZF)
    broadcasts against [..., K] (UAV k's value at its own BS).
    """
    if beamformer == "mrt":
        diag = torch.diagonal(gram_served, dim1=-2, dim2=-1).real  # |h_{s(j),j}|^2, [..., K]
        return gram_served * torch.rsqrt(diag.clamp_min(torch.finfo(diag.dtype).tiny)).unsqueeze(-2)
    if beamformer not in ("zf", "rzf"):
        raise ValueError(f"beamformer={beamformer!r}: allowed values are {BEAMFORMERS}")
    real = gram_served.real.dtype
    same = (serving.unsqueeze(-1) == serving.unsqueeze(-2)).to(real)  # [..., K, K]: UAVs of one BS
    if beamformer == "zf":  # as precoded_gains: the normalised Gram, loaded by eps (sqrt(eps) if singular)
        scale = torch.rsqrt(torch.diagonal(gram_served, dim1=-2, dim2=-1).real.clamp_min(torch.finfo(real).tiny))
        outer = scale.unsqueeze(-1) * scale.unsqueeze(-2)
        correlation = gram_served * outer * same
        eye = torch.eye(same.shape[-1], dtype=real, device=same.device)
        eps = torch.finfo(real).eps
        q, info = torch.linalg.inv_ex(correlation + eye * eps)
        if bool((info != 0).any()):
            q = torch.linalg.inv(correlation + eye * eps**0.5)
        q = q * outer * same
    else:
        alpha = torch.as_tensor(regularisation, dtype=real, device=same.device).expand(serving.shape)
        q = torch.linalg.inv(gram_served * same + torch.diag_embed(alpha)) * same
    y = gram_served @ q  # [..., K, K]: h_{s(j),k}^H (unnormalised w_j)
    norm_sq = (q.conj() * y).sum(-2).real  # |w_j|^2
    return y * torch.rsqrt(norm_sq.clamp_min(torch.finfo(norm_sq.dtype).tiny)).unsqueeze(-2)


def served_received_power_w(precoded_served: torch.Tensor, power_w: torch.Tensor) -> torch.Tensor:
    """R[..., k, j] = p_j |h_{s(j),k}^H w_j|^2 in watts from ``served_precoded_gains`` [..., K, K]
    (the same matrix as ``received_power_matrix_w``)."""
    gain_sq = precoded_served.real.square() + precoded_served.imag.square()
    return gain_sq * power_w.unsqueeze(-2)


def sinr(received_w: torch.Tensor, noise_w: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """SINR of every UAV from R [..., K, K]: returns (sinr, signal_w, interference_w), each [..., K].

    signal = R[k, k]; interference = sum_{j != k} R[k, j] (intra- and inter-cell beams).
    """
    signal_w = torch.diagonal(received_w, dim1=-2, dim2=-1)
    off_diagonal = 1.0 - torch.eye(received_w.shape[-1], device=received_w.device, dtype=received_w.dtype)
    interference_w = (received_w * off_diagonal).sum(-1)
    return signal_w / (interference_w + noise_w), signal_w, interference_w


def rss_bucket(rss_dbm: torch.Tensor) -> torch.Tensor:
    """The paper's three RSS states: 0 if < -120 dBm, 1 if in [-120, -40) dBm, 2 if >= -40 dBm."""
    return (rss_dbm >= RSS_LOW_DBM).long() + (rss_dbm >= RSS_HIGH_DBM).long()
