"""Physics against theory and hand-computed cases (docs/design.md, physics; paper eqs. 1-4).

Every expected value here comes from a formula written out in the test (path loss, noise,
E|h|^2 = Nt beta, ZF's 1 / [(H H^H)^-1]_kk, ...) or from a direct, loop-free reference computed in
float64 (h^H h, sum_p coef_p sqrt(Nt) a(phi_p)), never from the function under test itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_torchrl import physics

C_M_S = 299_792_458.0
CARRIER_HZ = 2.4e9
EXPONENT = 3.8
NOISE_W = 10.0 ** ((-174.0 + 10.0 * math.log10(20e6) + 9.0 - 30.0) / 10.0)  # -91.99 dBm
BS_XY = torch.tensor([[0.0, 0.0], [500.0, 500.0]])
BROADSIDE = torch.tensor([math.pi / 4, -3 * math.pi / 4])
PROPERTY = settings(max_examples=25, deadline=None, derandomize=True)


def hand_pathloss_db(distance_m):
    """20 log10(4 pi / lambda) + 38 log10(l), lambda = c / 2.4 GHz, written out by hand."""
    lam = C_M_S / CARRIER_HZ
    return 20.0 * np.log10(4.0 * np.pi / lam) + 38.0 * np.log10(distance_m)


def hand_beta(distance_m):
    return 10.0 ** (-hand_pathloss_db(distance_m) / 10.0)


def reference_channel(coef, angle, nt, spacing_wl=0.5):
    """h = sum_p coef_p sqrt(Nt) a(phi_p) with a(.) written out: exp(-j 2 pi d n sin phi) / sqrt(Nt)."""
    coef = coef.to(torch.complex128)
    n = torch.arange(nt, dtype=torch.float64)
    phase = -2.0 * math.pi * spacing_wl * torch.sin(angle.to(torch.float64))[..., None] * n
    a = torch.exp(1j * phase) / math.sqrt(nt)
    return (coef[..., None] * math.sqrt(nt) * a).sum(-2)


def cell_links(uav_xy, *, num_bs, nt, beamformer, generator, alpha=0.0, rician_k_db=6.0, subpaths=8, spread_deg=10.0):
    """The physics pipeline of one slot in float64; returns everything a test may check by hand."""
    uav_xy = uav_xy.to(torch.float64)
    distance, angle = physics.bs_geometry(uav_xy, BS_XY[:num_bs].double(), BROADSIDE[:num_bs].double(), 20.0, 10.0)
    gain = physics.large_scale_gain(distance, CARRIER_HZ, EXPONENT)  # [..., NB, K]
    serving = physics.association(gain)
    power = physics.power_allocation_w(serving, 20.0).double()
    coef, path_angle = physics.rician_paths(
        gain, angle, rician_k_db, subpaths, math.radians(spread_deg), generator
    )
    h = physics.synthesize_channel(coef, path_angle, nt)  # [..., NB, K, Nt]
    precoded = physics.precoded_gains(physics.gram_matrices(h), serving, beamformer, alpha)
    received = physics.received_power_matrix_w(precoded, serving, power)
    return {"h": h, "gain": gain, "serving": serving, "power": power, "received": received}


def masked_off_diagonal_sum(matrix):
    """sum_{j != k} R[k, j], summing the off-diagonal entries alone (no cancellation against R[k, k])."""
    return (matrix * (1.0 - torch.eye(matrix.shape[-1], dtype=matrix.dtype))).sum(-1)


# ----------------------------------------------------------------- scalar formulas
def test_noise_power_is_thermal_plus_bandwidth_plus_noise_figure():
    assert physics.noise_power_w(20e6, 9.0) == pytest.approx(NOISE_W, rel=1e-12)
    # -174 + 73.0103 + 9 = -91.9897 dBm = 6.3246e-13 W
    assert physics.noise_power_w(20e6, 9.0) == pytest.approx(6.3246e-13, rel=1e-4)
    assert physics.noise_power_w(1.0, 0.0) == pytest.approx(10.0 ** (-20.4), rel=1e-12)  # -174 dBm in W


def test_wavelength():
    assert physics.wavelength_m(2.4e9) == pytest.approx(0.124913524, rel=1e-8)


def test_pathloss_matches_hand_formula():
    distance = np.array([1.0, 10.0, 20.0, 100.0, 707.1])
    got = physics.pathloss_db(torch.tensor(distance, dtype=torch.float64), CARRIER_HZ, EXPONENT).numpy()
    np.testing.assert_allclose(got, hand_pathloss_db(distance), rtol=0, atol=1e-9)
    assert got[0] == pytest.approx(40.052, abs=1e-3)  # free-space loss at 1 m: 20 log10(100.6)
    assert got[3] - got[1] == pytest.approx(38.0, abs=1e-9)  # 38 dB per decade
    beta = physics.large_scale_gain(torch.tensor(distance, dtype=torch.float64), CARRIER_HZ, EXPONENT).numpy()
    np.testing.assert_allclose(beta, hand_beta(distance), rtol=1e-12)


def test_dbm_conversions():
    w = torch.tensor([1.0, 1e-3, 20.0, 1e-15], dtype=torch.float64)
    np.testing.assert_allclose(physics.w_to_dbm(w).numpy(), [30.0, 0.0, 43.0103, -120.0], atol=1e-4)
    np.testing.assert_allclose(physics.dbm_to_w(torch.tensor([30.0, -40.0], dtype=torch.float64)).numpy(), [1.0, 1e-7])


def test_rss_bucket_thresholds():
    rss = torch.tensor([-200.0, -120.01, -120.0, -80.0, -40.01, -40.0, -39.99, 10.0])
    assert physics.rss_bucket(rss).tolist() == [0, 0, 1, 1, 1, 2, 2, 2]


# --------------------------------------------------------------- geometry, association
def test_bs_geometry_hand_case():
    # UAV at (3, 4) seen from BS 0 at (0, 0) (broadside +45 deg) and mirrored from BS 1 at (500, 500)
    uav = torch.tensor([[3.0, 4.0], [497.0, 496.0]], dtype=torch.float64)
    distance, angle = physics.bs_geometry(uav, BS_XY.double(), BROADSIDE.double(), 20.0, 10.0)
    assert distance.shape == angle.shape == (2, 2)
    assert distance[0, 0].item() == pytest.approx(math.sqrt(9 + 16 + 100))
    assert distance[1, 1].item() == pytest.approx(math.sqrt(9 + 16 + 100))
    expected = math.atan2(4, 3) - math.pi / 4
    assert angle[0, 0].item() == pytest.approx(expected)
    assert angle[1, 1].item() == pytest.approx(expected)
    # broadside: a UAV on the diagonal is at angle 0 from both arrays
    _, on_axis = physics.bs_geometry(torch.tensor([[250.0, 250.0]]), BS_XY, BROADSIDE, 20.0, 10.0)
    assert on_axis.abs().max().item() < 1e-6


@PROPERTY
@given(xy=st.lists(st.tuples(st.floats(0, 500), st.floats(0, 500)), min_size=1, max_size=12))
def test_association_picks_the_nearest_bs(xy):
    uav = torch.tensor(xy, dtype=torch.float64)
    distance, _ = physics.bs_geometry(uav, BS_XY.double(), BROADSIDE.double(), 20.0, 10.0)
    serving = physics.association(physics.large_scale_gain(distance, CARRIER_HZ, EXPONENT))
    d = np.array([[math.hypot(x - bx, y - by) for bx, by in ((0, 0), (500, 500))] for x, y in xy])
    clear = np.abs(d[:, 0] - d[:, 1]) > 1e-6
    assert np.array_equal(serving.numpy()[clear], d.argmin(1)[clear])


def test_power_split_equals_tx_power_over_number_served():
    serving = torch.tensor([[0, 0, 1, 0, 1], [1, 1, 1, 1, 1]])
    power = physics.power_allocation_w(serving, 20.0)
    np.testing.assert_allclose(power[0].numpy(), [20 / 3, 20 / 3, 10, 20 / 3, 10], rtol=1e-6)
    np.testing.assert_allclose(power[1].numpy(), [4.0] * 5, rtol=1e-6)
    assert physics.power_allocation_w(torch.zeros(1, dtype=torch.long), 20.0).item() == pytest.approx(20.0)


# ----------------------------------------------------------------- steering, channel
@pytest.mark.parametrize("nt", [1, 2, 7, 8, 128])
def test_ula_steering_is_unit_norm(nt):
    angle = torch.linspace(-math.pi, math.pi, 37, dtype=torch.float64)
    a = physics.ula_steering(angle, nt)
    assert a.shape == (37, nt)
    np.testing.assert_allclose(torch.linalg.vector_norm(a, dim=-1).numpy(), 1.0, rtol=1e-12)


def test_ula_steering_hand_case():
    # phi = 30 deg, d = lambda / 2: phase step -pi sin(phi) = -pi / 2, so a = [1, -j, -1, j] / 2
    a = physics.ula_steering(torch.tensor(math.pi / 6, dtype=torch.float64), 4)
    expected = np.array([1, -1j, -1, 1j]) / 2
    np.testing.assert_allclose(a.numpy(), expected, atol=1e-12)
    broadside = physics.ula_steering(torch.tensor(0.0, dtype=torch.float64), 5)
    np.testing.assert_allclose(broadside.numpy(), np.full(5, 5**-0.5), atol=1e-12)


@PROPERTY
@given(
    nt=st.sampled_from([1, 2, 3, 7, 8, 12, 16, 30, 64, 128]),
    paths=st.integers(1, 9),
    batch=st.lists(st.integers(1, 3), max_size=2),
    spacing=st.sampled_from([0.5, 0.3, 1.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_synthesize_channel_equals_sum_of_scaled_steering_vectors(nt, paths, batch, spacing, seed):
    g = torch.Generator().manual_seed(seed)
    shape = (*batch, paths)
    coef = torch.complex(torch.randn(shape, generator=g, dtype=torch.float64), torch.randn(shape, generator=g, dtype=torch.float64))
    angle = (torch.rand(shape, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
    expected = reference_channel(coef, angle, nt, spacing)
    got = physics.synthesize_channel(coef, angle, nt, spacing)
    assert got.shape == (*batch, nt) and got.dtype == torch.complex128
    scale = coef.abs().sum(-1, keepdim=True).numpy()
    assert np.all(np.abs(got.numpy() - expected.numpy()) <= 1e-10 * scale)
    # the same through ula_steering itself (the documented reference implementation)
    via_ula = (coef[..., None] * math.sqrt(nt) * physics.ula_steering(angle, nt, spacing)).sum(-2)
    assert np.all(np.abs(got.numpy() - via_ula.numpy()) <= 1e-10 * scale)
    # and in float32, the env's precision, to float32 accuracy
    got32 = physics.synthesize_channel(coef.to(torch.complex64), angle.float(), nt, spacing)
    assert np.all(np.abs(got32.numpy() - expected.numpy()) <= 1e-4 * scale)


@PROPERTY
@given(k=st.integers(1, 6), nt=st.integers(1, 20), batch=st.lists(st.integers(1, 3), max_size=2), seed=st.integers(0, 2**31 - 1))
def test_gram_equals_direct_inner_products(k, nt, batch, seed):
    g = torch.Generator().manual_seed(seed)
    pairs = torch.randn((*batch, k, 2, nt), generator=g, dtype=torch.float64)
    h = pairs[..., 0, :].numpy() + 1j * pairs[..., 1, :].numpy()  # [..., K, Nt]
    direct = np.einsum("...kn,...jn->...kj", h.conj(), h)  # G[k, j] = h_k^H h_j
    np.testing.assert_allclose(physics.gram_matrices(torch.from_numpy(h)).numpy(), direct, atol=1e-10)


# ------------------------------------------------------------- precoders and SINR
def test_mrt_precoded_gains_on_a_hand_built_channel():
    # h0 = (1, 0), h1 = (j, j): |h1| = sqrt 2, h0^H h1 = j
    h = torch.tensor([[[1.0, 0.0], [1j, 1j]]], dtype=torch.complex128)  # [NB=1, K=2, Nt=2]
    serving = torch.tensor([0, 0])
    y = physics.precoded_gains(physics.gram_matrices(h), serving, "mrt")
    # Y[k, j] = h_k^H h_j / |h_j|
    expected = np.array([[1.0, 1j / math.sqrt(2)], [-1j, math.sqrt(2)]])
    np.testing.assert_allclose(y[0].numpy(), expected, atol=1e-12)
    received = physics.received_power_matrix_w(y, serving, torch.tensor([10.0, 10.0], dtype=torch.float64))
    np.testing.assert_allclose(received.numpy(), [[10.0, 5.0], [10.0, 20.0]], atol=1e-12)
    sinr, signal, interference = physics.sinr(received, 2.0)
    np.testing.assert_allclose(signal.numpy(), [10.0, 20.0])
    np.testing.assert_allclose(interference.numpy(), [5.0, 10.0])
    np.testing.assert_allclose(sinr.numpy(), [10 / 7, 20 / 12])


def test_single_uav_mrt_snr_is_p_h2_over_noise():
    uav_xy = torch.tensor([[[40.0, 30.0]], [[120.0, 5.0]], [[5.0, 300.0]]], dtype=torch.float64)  # [B=3, K=1, 2]
    distance, angle = physics.bs_geometry(uav_xy, BS_XY[:1].double(), BROADSIDE[:1].double(), 20.0, 10.0)
    beta = torch.from_numpy(hand_beta(np.sqrt((uav_xy.numpy() ** 2).sum(-1) + 100.0)))[:, None, :]  # [B, 1, 1]
    draws = dict(rician_k_db=6.0, num_subpaths=8, angular_spread_rad=math.radians(10.0))
    h = physics.rician_channel(beta, angle, 32, generator=torch.Generator().manual_seed(7), **draws)
    coef, path_angle = physics.rician_paths(beta, angle, generator=torch.Generator().manual_seed(7), **draws)
    h_sq = (reference_channel(coef, path_angle, 32).abs() ** 2).sum(-1)[:, 0, 0]  # |h|^2 by hand, [B]
    serving = torch.zeros(3, 1, dtype=torch.long)
    power = physics.power_allocation_w(serving, 20.0).double()
    assert power.flatten().tolist() == [20.0, 20.0, 20.0]
    received = physics.received_power_matrix_w(
        physics.precoded_gains(physics.gram_matrices(h), serving, "mrt"), serving, power
    )
    snr, signal, interference = physics.sinr(received, NOISE_W)
    np.testing.assert_allclose(snr[:, 0].numpy(), 20.0 * h_sq.numpy() / NOISE_W, rtol=1e-9)
    assert interference.abs().max().item() == 0.0


def test_zf_single_cell_leaves_no_interference():
    g = torch.Generator().manual_seed(0)
    uav_xy = torch.rand(8, 5, 2, generator=g, dtype=torch.float64) * 200.0
    out = cell_links(uav_xy, num_bs=1, nt=16, beamformer="zf", generator=g)
    received = out["received"]
    sinr, signal, interference = physics.sinr(received, NOISE_W)
    assert (interference <= 1e-12 * signal).all()
    np.testing.assert_allclose((sinr * NOISE_W).numpy(), signal.numpy(), rtol=1e-9)
    # theory: the unit-norm ZF beam gives |h_k^H w_k|^2 = 1 / [(H H^H)^-1]_kk
    h = out["h"][:, 0].numpy()  # [B, K, Nt]
    inv = np.linalg.inv(np.einsum("bkn,bjn->bkj", h.conj(), h))
    expected = out["power"].numpy() / np.real(np.diagonal(inv, axis1=-2, axis2=-1))
    np.testing.assert_allclose(signal.numpy(), expected, rtol=1e-8)


@pytest.mark.parametrize("beamformer", ["zf", "rzf"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_zf_rzf_two_uavs_on_the_same_spot_stay_finite(beamformer, dtype):
    """Two UAVs at the same position have identical channels, so the Gram matrix is singular: the
    docstring promises finite gains (ZF loads the inverse), and finite SINR for every UAV."""
    g = torch.Generator().manual_seed(3)
    uav_xy = torch.tensor([[[120.0, 80.0], [120.0, 80.0], [200.0, 40.0]]], dtype=dtype)
    distance, angle = physics.bs_geometry(uav_xy, BS_XY[:1].to(dtype), BROADSIDE[:1].to(dtype), 20.0, 10.0)
    gain = physics.large_scale_gain(distance, CARRIER_HZ, EXPONENT)
    coef, path_angle = physics.rician_paths(gain, angle, 6.0, 8, math.radians(10.0), g)
    h = physics.synthesize_channel(coef, path_angle, 16)
    h = torch.cat([h[..., :1, :], h[..., :1, :], h[..., 2:, :]], -2)  # UAV 1's channel is UAV 0's, exactly
    gram = physics.gram_matrices(h)
    serving = torch.zeros(1, 3, dtype=torch.long)
    alpha = torch.full((1, 1, 3), 1e-3, dtype=dtype)
    precoded = physics.precoded_gains(gram, serving, beamformer, alpha if beamformer == "rzf" else 0.0)
    assert torch.isfinite(precoded.real).all() and torch.isfinite(precoded.imag).all()
    received = physics.received_power_matrix_w(precoded, serving, torch.full((1, 3), 20.0 / 3, dtype=dtype))
    sinr, _, _ = physics.sinr(received, NOISE_W)
    assert torch.isfinite(sinr).all() and (sinr >= 0).all()


def test_zf_two_cells_cancels_only_its_own_cell():
    g = torch.Generator().manual_seed(1)
    uav_xy = torch.cat([torch.rand(6, 3, 2, generator=g) * 150, 500 - torch.rand(6, 3, 2, generator=g) * 150], 1)
    out = cell_links(uav_xy, num_bs=2, nt=16, beamformer="zf", generator=g)
    assert out["serving"].tolist() == [[0, 0, 0, 1, 1, 1]] * 6
    received, signal = out["received"], torch.diagonal(out["received"], dim1=-2, dim2=-1)
    same_cell = out["serving"][:, :, None] == out["serving"][:, None, :]
    off = ~torch.eye(6, dtype=torch.bool)
    assert (received[same_cell & off].reshape(6, -1) <= 1e-12 * signal.max()).all()
    assert (received[~same_cell] > 0).all()


def test_rzf_interference_is_small_but_nonzero_and_interpolates_zf_and_mrt():
    g = torch.Generator().manual_seed(2)
    uav_xy = 30.0 + torch.rand(8, 4, 2, generator=g, dtype=torch.float64) * 120.0
    state = g.get_state()
    links = {}
    for name, bf in (("zf", "zf"), ("mrt", "mrt"), ("rzf", "rzf")):
        g.set_state(state)  # identical channel draws for the three precoders
        power = 20.0 / 4
        alpha = NOISE_W / power if bf == "rzf" else 0.0  # ZF is alpha = 0
        links[name] = cell_links(uav_xy, num_bs=1, nt=16, beamformer=bf, generator=g, alpha=alpha)
    assert torch.equal(links["zf"]["h"], links["rzf"]["h"])
    signal = torch.diagonal(links["rzf"]["received"], dim1=-2, dim2=-1)
    interference = {k: masked_off_diagonal_sum(v["received"]) for k, v in links.items()}
    assert (interference["rzf"] > 1e6 * interference["zf"]).all() and (interference["rzf"] > 0).all()  # nonzero
    assert (interference["zf"] < 1e-12 * signal).all()
    # small: far below MRT's, and below the noise floor it trades against (alpha = sigma^2 / p)
    assert (interference["rzf"] < NOISE_W).all()
    assert interference["rzf"].median() < 1e-3 * signal.median()
    assert interference["rzf"].sum() < 1e-3 * interference["mrt"].sum()
    # theory: W = H^H (H H^H + alpha I)^-1 tends to ZF as alpha -> 0 and to MRT as alpha -> infinity
    h = links["zf"]["h"]
    gram, serving = physics.gram_matrices(h), links["zf"]["serving"]
    small = physics.precoded_gains(gram, serving, "rzf", 1e-12 * NOISE_W).abs()
    huge = physics.precoded_gains(gram, serving, "rzf", 1e8).abs()
    np.testing.assert_allclose(small.numpy(), physics.precoded_gains(gram, serving, "zf").abs().numpy(), atol=1e-9 * small.max().item())
    np.testing.assert_allclose(huge.numpy(), physics.precoded_gains(gram, serving, "mrt").abs().numpy(), rtol=1e-6)


def test_mrt_has_interference_equal_to_the_hand_formula():
    g = torch.Generator().manual_seed(3)
    uav_xy = torch.rand(4, 3, 2, generator=g, dtype=torch.float64) * 500.0
    out = cell_links(uav_xy, num_bs=2, nt=16, beamformer="mrt", generator=g)
    h, serving, power = out["h"].numpy(), out["serving"].numpy(), out["power"].numpy()
    b, k = serving.shape
    expected = np.zeros((b, k, k))
    for s in range(b):
        for i in range(k):
            for j in range(k):
                hb = h[s, serving[s, j]]  # the serving BS of beam j
                w = hb[j] / np.linalg.norm(hb[j])
                expected[s, i, j] = power[s, j] * abs(np.vdot(hb[i], w)) ** 2
    np.testing.assert_allclose(out["received"].numpy(), expected, rtol=1e-9)
    assert (masked_off_diagonal_sum(out["received"]) > 0).all()


# ------------------------------------------------------------------ Monte Carlo
def test_monte_carlo_mean_mrt_signal_is_p_nt_beta_with_slope_38_db_per_decade():
    n, nt, p = 3000, 128, 20.0
    distance = np.geomspace(20.0, 200.0, 5)  # one decade
    beta = torch.from_numpy(hand_beta(distance)).float().expand(n, -1)  # [N, D]
    angle = torch.full_like(beta, 0.3)
    g = torch.Generator().manual_seed(11)
    h = physics.rician_channel(beta, angle, nt, 6.0, 8, math.radians(10.0), g)  # [N, D, Nt]
    serving = torch.zeros(n, len(distance), 1, dtype=torch.long)
    gram = physics.gram_matrices(h[..., None, None, :])  # [N, D, NB=1, K=1, K=1]
    received = physics.received_power_matrix_w(
        physics.precoded_gains(gram, serving, "mrt"), serving, torch.full((n, len(distance), 1), p)
    )
    mean_db = 10 * np.log10(received[..., 0, 0].double().mean(0).numpy())
    expected_db = 10 * np.log10(p * nt) - hand_pathloss_db(distance)  # E|h|^2 = Nt beta
    np.testing.assert_allclose(mean_db, expected_db, atol=0.3)
    slope = np.polyfit(np.log10(distance), mean_db, 1)[0]
    assert slope == pytest.approx(-38.0, abs=0.5)


def test_monte_carlo_mrt_interference_under_rich_scattering():
    """kappa -> 0 with a huge angular spread: the sub-path angles are uniform on the circle.

    For a beam w independent of h_k, E[|h_k^H w|^2 | w] = beta_k Nt w^H R w with the ULA's spatial
    covariance under uniform azimuth R[n, m] = J0(pi (n - m)) / Nt. (Note: R is NOT I / Nt for a
    half-wavelength ULA, so E|h_k^H w_j|^2 is 1.3-1.8 beta_k, not beta_k; see the report.) For the
    selection vector w = e_0, w^H R w = 1 / Nt and the mean is exactly beta_k, as for i.i.d. fading.
    """
    n, nt, subpaths = 8000, 16, 64
    g = torch.Generator().manual_seed(5)
    beta = torch.tensor([3e-10, 7e-12], dtype=torch.float64).expand(n, 2)  # two UAVs, different gains
    angle = torch.tensor([0.4, -0.9], dtype=torch.float64).expand(n, 2)
    coef, path_angle = physics.rician_paths(beta, angle, -100.0, subpaths, math.radians(1e4), g)
    h = physics.synthesize_channel(coef, path_angle, nt)  # [N, K=2, Nt]
    serving = torch.zeros(n, 2, dtype=torch.long)
    y = physics.precoded_gains(physics.gram_matrices(h[:, None]), serving, "mrt")[:, 0]  # [N, K, K]
    power = torch.ones(n, 2, dtype=torch.float64)
    received = physics.received_power_matrix_w(y[:, None], serving, power)  # p = 1 W
    idx = torch.arange(nt, dtype=torch.float64)
    r = torch.special.bessel_j0(math.pi * (idx[:, None] - idx[None, :])).to(torch.complex128) / nt
    for k, j in ((0, 1), (1, 0)):
        w = h[:, j] / torch.linalg.vector_norm(h[:, j], dim=-1, keepdim=True)
        theory = nt * torch.einsum("bn,nm,bm->b", w.conj(), r, w).real.mean()
        measured = received[:, k, j].mean() / beta[0, k]
        assert measured.item() == pytest.approx(theory.item(), rel=0.05)
        assert 1.1 < theory.item() < 2.0  # the covariance is far from white
        per_antenna = (h[:, k, 0].abs() ** 2).mean() / beta[0, k]  # |h_k^H e_0|^2
        assert per_antenna.item() == pytest.approx(1.0, rel=0.05)


def test_mrt_interference_under_iid_fading_is_beta():
    """With i.i.d. Rayleigh fading h ~ CN(0, beta I), the MRT beam w_j = h_j / |h_j| is independent
    of h_k and unit norm, so E|h_k^H w_j|^2 = beta_k exactly: the precoder and received-power code
    must reproduce it (the channel itself comes from the Gaussian draw here, not the angle model)."""
    n, nt = 20000, 32
    g = torch.Generator().manual_seed(11)
    beta = torch.tensor([2e-9, 5e-12], dtype=torch.float64)
    h = torch.complex(torch.randn(n, 2, nt, generator=g, dtype=torch.float64),
                      torch.randn(n, 2, nt, generator=g, dtype=torch.float64)) * (beta[:, None] / 2).sqrt()
    serving = torch.zeros(n, 2, dtype=torch.long)
    y = physics.precoded_gains(physics.gram_matrices(h[:, None]), serving, "mrt")
    received = physics.received_power_matrix_w(y, serving, torch.ones(n, 2, dtype=torch.float64))
    # interference of beam 1 at UAV 0 and of beam 0 at UAV 1, normalised by the victim's beta
    assert (received[:, 0, 1].mean() / beta[0]).item() == pytest.approx(1.0, rel=0.03)
    assert (received[:, 1, 0].mean() / beta[1]).item() == pytest.approx(1.0, rel=0.03)
    # and the MRT signal power is E|h|^2 = Nt beta (array gain Nt)
    assert (received[:, 0, 0].mean() / (nt * beta[0])).item() == pytest.approx(1.0, rel=0.02)


def test_los_to_scattered_power_ratio_is_kappa():
    n, nt, kappa_db = 6000, 32, 6.0
    kappa = 10 ** (kappa_db / 10)
    beta = torch.full((n,), 2e-11, dtype=torch.float64)
    coef, path_angle = physics.rician_paths(beta, torch.full_like(beta, 0.2), kappa_db, 8, math.radians(10), torch.Generator().manual_seed(9))
    los = physics.synthesize_channel(coef[:, :1], path_angle[:, :1], nt)
    scattered = physics.synthesize_channel(coef[:, 1:], path_angle[:, 1:], nt)
    p_los, p_sc = (los.abs() ** 2).sum(-1), (scattered.abs() ** 2).sum(-1)
    # the LoS power is deterministic: Nt beta kappa / (kappa + 1)
    np.testing.assert_allclose(p_los.numpy(), nt * 2e-11 * kappa / (kappa + 1), rtol=1e-9)
    assert (p_sc.mean() / (nt * 2e-11 / (kappa + 1))).item() == pytest.approx(1.0, rel=0.05)
    assert (p_los.mean() / p_sc.mean()).item() == pytest.approx(kappa, rel=0.05)
    # the LoS phase is uniform: E e^{j psi} = 0
    assert abs(coef[:, 0].mean().item()) / math.sqrt(2e-11) < 0.05
    # scattered coefficients: E|coef_l|^2 = beta / ((kappa + 1) L), zero mean
    assert ((coef[:, 1:].abs() ** 2).mean() / (2e-11 / ((kappa + 1) * 8))).item() == pytest.approx(1.0, rel=0.03)


def test_laplacian_subpath_angles_have_the_angular_spread_as_std():
    n, spread = 5000, math.radians(10.0)
    beta = torch.full((n,), 1e-10, dtype=torch.float64)
    los_angle = torch.full_like(beta, -0.7)
    _, path_angle = physics.rician_paths(beta, los_angle, 6.0, 8, spread, torch.Generator().manual_seed(4))
    assert torch.equal(path_angle[:, 0], los_angle)  # path 0 is the LoS
    offset = (path_angle[:, 1:] - los_angle[:, None]).flatten()
    assert offset.std().item() == pytest.approx(spread, rel=0.03)
    assert abs(offset.mean().item()) < 0.02 * spread
    # Laplacian, not Gaussian: E|x| = std / sqrt(2) (a Gaussian has std sqrt(2 / pi) = 0.80 std)
    assert (offset.abs().mean() / offset.std()).item() == pytest.approx(1 / math.sqrt(2), rel=0.02)


# ------------------------------------------------------- batch dims and devices
def test_every_function_accepts_extra_leading_batch_dims(device):
    g = torch.Generator(device=device).manual_seed(0)
    batch, k, nb, nt = (2, 3), 4, 2, 8
    uav = torch.rand((*batch, k, 2), generator=g, device=device) * 500
    bs, broadside = BS_XY.to(device), BROADSIDE.to(device)
    distance, angle = physics.bs_geometry(uav, bs, broadside, 20.0, 10.0)
    assert distance.shape == angle.shape == (*batch, nb, k) and distance.device.type == device.type
    gain = physics.large_scale_gain(distance, CARRIER_HZ, EXPONENT)
    assert physics.pathloss_db(distance, CARRIER_HZ, EXPONENT).shape == (*batch, nb, k)
    serving = physics.association(gain)
    power = physics.power_allocation_w(serving, 20.0)
    assert serving.shape == power.shape == (*batch, k)
    coef, path_angle = physics.rician_paths(gain, angle, 6.0, 8, math.radians(10), g)
    assert coef.shape == path_angle.shape == (*batch, nb, k, 9)
    assert physics.rician_channel(gain, angle, nt, 6.0, 8, math.radians(10), g).shape == (*batch, nb, k, nt)
    assert physics.ula_steering(angle, nt).shape == (*batch, nb, k, nt)
    h = physics.synthesize_channel(coef, path_angle, nt)
    assert h.shape == (*batch, nb, k, nt) and h.device.type == device.type
    gram = physics.gram_matrices(h)
    assert gram.shape == (*batch, nb, k, k)
    torch.testing.assert_close(physics.gram_matrices(h[1, 0]), gram[1, 0])
    for bf in physics.BEAMFORMERS:
        alpha = (physics.noise_power_w(20e6, 9.0) / power).unsqueeze(-2) if bf == "rzf" else 0.0
        y = physics.precoded_gains(gram, serving, bf, alpha)
        received = physics.received_power_matrix_w(y, serving, power)
        sinr, signal, interference = physics.sinr(received, NOISE_W)
        assert y.shape == (*batch, nb, k, k) and received.shape == (*batch, k, k) and sinr.shape == (*batch, k)
        # each scenario of the batch equals the same computation on that scenario alone
        for i in range(batch[0]):
            for j in range(batch[1]):
                a = alpha[i, j] if bf == "rzf" else 0.0
                alone = physics.received_power_matrix_w(
                    physics.precoded_gains(gram[i, j], serving[i, j], bf, a), serving[i, j], power[i, j]
                )
                torch.testing.assert_close(alone, received[i, j], rtol=1e-4, atol=1e-6 * received.max().item())
        assert physics.rss_bucket(physics.w_to_dbm(signal)).shape == (*batch, k)
    # the batched geometry equals the one-scenario geometry
    d00, a00 = physics.bs_geometry(uav[1, 2], bs, broadside, 20.0, 10.0)
    torch.testing.assert_close(d00, distance[1, 2])
    torch.testing.assert_close(a00, angle[1, 2])


# ------------------------------------------------- served columns (the env's kernels)
def random_links(seed, batch, num_bs, k, nt, dtype, colocated=False):
    """Random channels [batch, NB, K, Nt], random association (scenario 0: every UAV on BS 0) and
    the equal power split; colocated: UAV 1 has UAV 0's channels exactly, at every BS."""
    g = torch.Generator().manual_seed(seed)
    h = torch.complex(torch.randn(batch, num_bs, k, nt, generator=g, dtype=dtype), torch.randn(batch, num_bs, k, nt, generator=g, dtype=dtype))
    if colocated:
        h[:, :, 1] = h[:, :, 0]
    serving = torch.randint(0, num_bs, (batch, k), generator=g)
    serving[0] = 0
    return h, serving, physics.power_allocation_w(serving, 20.0).to(dtype)


@pytest.mark.parametrize("num_bs", [1, 2, 3])
def test_served_gram_is_the_serving_bs_column_of_the_full_gram(num_bs):
    """S[k, j] = G[s(j), k, j], for any window width from the most UAVs a BS serves up to K."""
    h, serving, _ = random_links(0, 6, num_bs, 7, 12, torch.float64)
    full = physics.gram_matrices(h)  # [B, NB, K, K]
    expected = torch.gather(full, 1, serving[:, None, None, :].expand(-1, 1, 7, -1))[:, 0]
    least = physics.served_width(serving, num_bs)
    assert least == 7  # scenario 0 has every UAV on BS 0
    for width in (least, 7):
        got = physics.served_gram(h, serving, physics.served_columns(serving, num_bs, width))
        np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=0, atol=1e-12 * full.abs().max().item())
    # a batch where no BS serves more than 4 of the 7: the narrower window gives the same columns
    narrow = (torch.arange(7) % num_bs).expand(6, -1).contiguous()
    width = physics.served_width(narrow, num_bs)
    assert width == {1: 7, 2: 4, 3: 3}[num_bs]
    got = physics.served_gram(h, narrow, physics.served_columns(narrow, num_bs, width))
    expected = torch.gather(full, 1, narrow[:, None, None, :].expand(-1, 1, 7, -1))[:, 0]
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=0, atol=1e-12 * full.abs().max().item())


@pytest.mark.parametrize("beamformer", ["mrt", "zf", "rzf"])
@pytest.mark.parametrize("colocated", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_served_kernels_equal_the_per_bs_kernels(beamformer, colocated, dtype):
    """The env's kernels (served columns, one inverse per scenario for ZF / RZF) give the received
    power of precoded_gains + received_power_matrix_w on the full per-BS Gram, to float rounding;
    with two UAVs on one spot (a singular Gram) too, in float32, the env's precision (ZF's sqrt(eps)
    loading). In float64 ZF does not see that Gram as singular: both answers are then rounding
    noise amplified by a condition number of 1 / eps, and only finiteness is promised."""
    h, serving, power = random_links(1, 16, 2, 8, 32, dtype, colocated)
    alpha = 0.3 / power  # [B, K], RZF only: 1e-3 of the Gram's diagonal (2 Nt)
    per_bs = physics.precoded_gains(physics.gram_matrices(h), serving, beamformer, alpha[:, None] if beamformer == "rzf" else 0.0)
    expected = physics.received_power_matrix_w(per_bs, serving, power)
    served = physics.served_precoded_gains(physics.served_gram(h, serving), serving, beamformer, alpha if beamformer == "rzf" else 0.0)
    got = physics.served_received_power_w(served, power)
    assert torch.isfinite(got).all() and got.shape == expected.shape
    if colocated and dtype == torch.float64 and beamformer == "zf":
        return
    scale = expected.amax((-2, -1), keepdim=True)  # each scenario's strongest beam
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    assert ((got - expected).abs() <= tol * scale).all()
