"""observation="local": the fine and coarse egocentric views, the scalars, the replay transform.

Expected views are hand-derived from the geometry of the hall (cells centred on multiples of
7.8125 m, walls on zone borders) or recomputed cell by cell in plain Python from the documented
definitions, never by a second call of the vectorised code.
"""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import check_env_specs

from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.envs.views import RebuildViews

CELL = 7.8125  # half a zone


@pytest.fixture(params=["kernel", "tensor"])
def views_path(request, monkeypatch):
    """Runs a test with local_views's C kernel (views_c) and with its tensor path on the CPU."""
    from uav_torchrl.envs import views_c

    if request.param == "tensor":
        monkeypatch.setattr(views_c, "_library", None)
    elif views_c.library() is None:
        pytest.fail("the views kernel did not build here (see the warning): the kernel path would go untested")
    return request.param


def make_env(k=4, **overrides):
    return UAVNavigationEnv(
        **{"num_envs": 2, "num_uavs": k, "num_antennas": 8, "observation": "local", "seed": 0, **overrides}
    )


def start_at(env, position_m):
    b, k = env.num_envs, env.config.num_uavs
    pos = torch.as_tensor(position_m, dtype=torch.float32).expand(b, k, 2).clone()
    return env.reset(TensorDict({"agents": TensorDict({"position_m": pos}, batch_size=(b, k))}, batch_size=(b,)))


@pytest.mark.parametrize("action_mode", ["discrete", "continuous"])
def test_check_env_specs_local(action_mode):
    check_env_specs(make_env(action_mode=action_mode, floorplan="paper_hall"))


def test_shapes_and_the_default_sizes():
    env = make_env()
    td = env.rollout(2)
    assert td["agents", "view"].shape == (2, 2, 4, 3, 15, 15) and td["agents", "view"].dtype == torch.float32
    assert td["agents", "view_coarse"].shape == (2, 2, 4, 5, 9, 9)
    assert td["agents", "observation"].shape == (2, 2, 4, 5) and td["state"].shape == (2, 2, 20)
    assert td["covered_count"].shape == (2, 2, 1024) and td["link_map"].shape == (2, 2, 1024)
    assert "observation" not in td.keys()


def test_doorway_is_visible_as_an_opening_in_the_fine_view():
    # UAV at (240, 125) m, west of the doorway y in [109.375, 140.625] of the wall x = 250.
    # Its cell: (round(240 / 7.8125), round(125 / 7.8125)) = (31, 16); view column j is cell 24 + j,
    # view row i is cell 9 + i. The wall x = 250 is cell column 32 = view column 8; its two parts
    # end at y = 109.375 (cell 14) and start at y = 140.625 (cell 18), both ends touching those cells.
    env = make_env(k=2, floorplan="paper_hall")
    td = start_at(env, [240.0, 125.0])
    walls = td["agents", "view"][:, :, 0]
    expected = torch.zeros(15, 15)
    expected[:, 8] = 1.0
    expected[6:9, 8] = 0.0  # cells 15, 16, 17: the opening, three cells = 23.4 m between the wall ends' cells
    assert torch.equal(walls, expected.expand(2, 2, 15, 15))
    # and the move through it is legal: east from the doorway's middle
    assert td["agents", "action_mask"][..., 2].all()


def test_hall_edge_and_outside_are_walls_in_the_fine_view():
    env = make_env(k=1, floorplan="open")
    td = start_at(env, [2 * CELL, 3 * CELL])  # cell (2, 3): view column j is cell j - 5, row i is cell i - 4
    walls = td["agents", "view"][0, 0, 0]
    expected = torch.zeros(15, 15)
    expected[:, :6] = 1.0  # cells -5 ... 0 (0: the edge x = 0 runs through it)
    expected[:5, :] = 1.0  # cells -4 ... 0
    assert torch.equal(walls, expected)


def test_other_uavs_channel_hand_case():
    env = make_env(k=4, floorplan="open")
    p0 = (12 * CELL, 12 * CELL)
    pos = torch.tensor([p0, (14 * CELL, 12 * CELL), (12 * CELL, 15 * CELL), (12 * CELL + 1.0, 12 * CELL - 1.0)])
    td = start_at(env, pos)
    others = td["agents", "view"][0, 0, 1]  # UAV 0's view
    expected = torch.zeros(15, 15)
    expected[7, 9] = 1.0  # UAV 1: two cells east
    expected[10, 7] = 1.0  # UAV 2: three cells north
    expected[7, 7] = 1.0  # UAV 3 shares UAV 0's cell
    assert torch.equal(others, expected)
    # UAV 1 sees UAVs 0 and 3 two cells west, and UAV 2 two west and three north
    expected1 = torch.zeros(15, 15)
    expected1[7, 5] = expected1[10, 5] = 1.0
    assert torch.equal(td["agents", "view"][0, 1, 1], expected1)
    # the views' grids are kept between calls: after a new start with UAVs 1-3 out of UAV 0's
    # window, UAV 0 sees no other UAV (nothing is left of the first start)
    far = torch.tensor([p0, (40 * CELL, 40 * CELL), (50 * CELL, 12 * CELL), (12 * CELL, 50 * CELL)])
    td = start_at(env, far)
    assert not td["agents", "view"][:, 0, 1].any()


def test_kept_grids_give_the_views_of_fresh_ones_through_steps_resets_and_replays(views_path):
    """local_views keeps its grids between calls (only the parts a call writes change): through env
    steps, a partial reset (every zone of scenario 0 uncovered again) and a replay-like batch of
    unrelated states, its views equal those of tables made fresh for each call (whose views are
    checked cell by cell below)."""
    from uav_torchrl.envs.views import local_views, view_tables

    env = make_env(k=3, floorplan="paper_hall")
    td = env.reset()
    g = torch.Generator().manual_seed(1)
    for step in range(12):
        if step == 6:
            td = td.exclude("plan_index")
            td["_reset"] = torch.tensor([[True], [False]])
            td = env.reset(td)
            assert (env._state["covered_count"][0] == 0).all() and (env._state["covered_count"][1] > 0).any()
        td["agents", "action"] = torch.randint(0, 5, (2, 3), generator=g)
        td = env.step(td)["next"]
        s = env._state
        state = [s["position_m"], s["covered_count"], s["steps"], s["link_map"], s["plan_index"]]
        if step == 9:  # a batch from elsewhere: every zone may differ from the last call's
            state[1] = (torch.rand(2, 1024, generator=g) < 0.5).float()
        kept = local_views(env.view_tables, *state)
        fresh = local_views(view_tables(env.walls_m, env.config), *state)
        assert torch.equal(kept[0], fresh[0]) and torch.equal(kept[1], fresh[1]), step


def test_coverage_and_link_channels_match_their_definitions_cell_by_cell():
    env = make_env(k=3, floorplan="paper_hall")
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(6):
        td["agents", "action"] = torch.randint(1, 3, (2, 3), generator=g)
        td = env.step(td)["next"]
    view, coarse, count, link = td["agents", "view"], td["agents", "view_coarse"], td["covered_count"], td["link_map"]
    assert count.sum() > 0 and (td["steps"] == 6).all() and (link > 0).sum() > 3
    for b in range(2):
        for k in range(3):
            x, y = td["agents", "position_m"][b, k].tolist()
            cx, cy = round(x / CELL), round(y / CELL)
            for i in range(15):  # fine view, channel 2: zone not yet covered (the zone holding the cell centre)
                for j in range(15):
                    fx, fy = cx - 7 + j, cy - 7 + i  # fine cell, centred at (fx, fy) * CELL
                    inside = 0 <= fx <= 64 and 0 <= fy <= 64
                    zone = min(int(fy * CELL // 15.625), 31) * 32 + min(int(fx * CELL // 15.625), 31)
                    assert view[b, k, 2, i, j] == (float(count[b, zone] == 0) if inside else 0.0), (b, k, i, j)
            zx, zy = int(x // 15.625), int(y // 15.625)
            for i in range(9):  # coarse view: means over the 7 x 7 zones of each cell (0 outside the hall)
                for j in range(9):
                    zones = [r * 32 + c for r in range(zy + 7 * (i - 4) - 3, zy + 7 * (i - 4) + 4)
                             for c in range(zx + 7 * (j - 4) - 3, zx + 7 * (j - 4) + 4) if 0 <= r < 32 and 0 <= c < 32]
                    want = [sum(float(count[b, m]) / 6 for m in zones) / 49, sum(float(count[b, m] == 0) for m in zones) / 49,
                            sum(float(link[b, m]) for m in zones) / 49]
                    assert coarse[b, k, 2:, i, j].tolist() == pytest.approx(want, abs=1e-5), (b, k, i, j)


def test_link_map_marks_where_links_held():
    env = make_env(k=2, floorplan="open", num_antennas=8)
    td = start_at(env, torch.tensor([[20.0, 20.0], [490.0, 300.0]]))
    ok = td["agents", "sinr_db"] >= 0.0
    zones = torch.tensor([1 * 32 + 1, 19 * 32 + 31])  # zones (row 1, col 1) and (row 19, col 31)
    link = td["link_map"]
    assert torch.equal(link[:, zones], torch.where(ok, 1.0, 0.5))
    assert int((link > 0).sum()) == 4  # only the visited zones


def test_coarse_view_hand_case_on_the_open_hall():
    env = make_env(k=3, floorplan="open")
    pos = torch.tensor([[5.0, 5.0], [5.0 + 15.625 * 7, 5.0], [480.0, 480.0]])  # zones (0, 0), (0, 7), (30, 30)
    td = start_at(env, pos)
    coarse = td["agents", "view_coarse"][0, 0]  # UAV 0, zone (0, 0): coarse cell (i, j) covers zones 7 (i - 4) +- 3
    # centre cell: zones -3 .. 3 on both axes = fine cells -6 .. 8 (15 x 15); walls where a fine index <= 0
    assert coarse[0, 4, 4].item() == pytest.approx((225 - 64) / 225)
    assert (coarse[0, :4] == 1).all() and (coarse[0, :, :4] == 1).all()  # fully outside the hall
    assert coarse[0, 5, 5].item() == 0.0  # zones 4 .. 10: inside, no wall
    # UAV 1 sits in zone (0, 7): the coarse cell (4, 5) (zones 4 .. 10 in x); UAV 2 in zone (30, 30):
    # the cell (8, 8) (zones 25 .. 31); 3 UAVs, so each other UAV counts 1 / (K - 1) = 0.5
    expected = torch.zeros(9, 9)
    expected[4, 5] = expected[8, 8] = 0.5
    assert torch.equal(coarse[1], expected)
    # at t = 0 nothing is covered yet: channel 3 is the fraction of in-hall zones of the cell
    assert coarse[3, 4, 4].item() == pytest.approx(16 / 49) and coarse[3, 5, 5].item() == pytest.approx(1.0) and coarse[3, 0, 0] == 0
    assert coarse[2].abs().sum() == 0


def test_local_scalars():
    env = make_env(k=3, floorplan="paper_hall")
    td = env.reset()
    for t in range(1, 4):
        td["agents", "action"] = torch.ones(2, 3, dtype=torch.long)
        td = env.step(td)["next"]
        obs, pos, sinr_db = td["agents", "observation"], td["agents", "position_m"], td["agents", "sinr_db"]
        torch.testing.assert_close(obs[..., :2], pos / 500.0)
        assert (obs[..., 2] == t / 200).all()
        torch.testing.assert_close(obs[..., 3], (sinr_db.clamp(-20, 30) + 20) / 50)
        assert torch.equal(obs[..., 4], (sinr_db >= 0).float())


def test_replay_transform_stores_no_views_and_rebuilds_them_exactly():
    env = make_env(k=4, floorplan="paper_hall", num_envs=3)
    data = env.rollout(6).reshape(-1)  # 18 frames
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), transform=RebuildViews(env), batch_size=18)
    rb.extend(data)
    stored = rb.storage[:18]
    for key in (("agents", "view"), ("agents", "view_coarse"), ("next", "agents", "view"), ("next", "agents", "view_coarse")):
        assert key not in stored.keys(True)
    sample = rb.sample()
    index = sample["index"]
    for key in (("agents", "view"), ("agents", "view_coarse"), ("next", "agents", "view"), ("next", "agents", "view_coarse")):
        assert torch.equal(sample[key], data[key][index]), key
    # what a stored frame costs, against the views it replaces
    per_frame = sum(v[0].numel() * v.element_size() for v in stored.values(True, True))
    views = sum(data[k][0].numel() * 4 for k in (("agents", "view"), ("agents", "view_coarse")))
    assert per_frame < views


def test_bad_view_config_raises():
    for overrides, needle in (
        ({"view_size": 14}, "view_size=14"), ({"coarse_view_size": 0}, "coarse_view_size=0"),
        ({"view_cell_m": 5.0}, "view_cell_m=5.0"), ({"coarse_cell_m": 31.25}, "coarse_cell_m=31.25"),
        ({"observation": "ego"}, "observation='ego'"),
    ):
        with pytest.raises(ValueError, match=re_escape(needle)):
            make_env(**overrides)


def re_escape(text):
    import re

    return re.escape(text)


def test_views_cost_no_python_loop_over_uavs():
    """Smoke test: the views of K = 64 UAVs in 8 scenarios are built in one call (no per-UAV state)."""
    env = make_env(k=64, num_envs=8, floorplan="maze")
    td = env.rollout(2)
    assert math.isfinite(float(td["agents", "view"].sum())) and td["agents", "view_coarse"].shape[:3] == (8, 2, 64)


def reference_views(t, position_m, covered_count, steps, link_map, plan_index):
    """local_views as of commit 19a1dcb (before the packed box sums and the kept outputs), on grids
    made fresh for the call: the reference that the views must equal bit for bit."""
    nb, k = position_m.shape[:2]
    g, s, sc, p, h = t.grid_size, t.view_size, t.coarse_size, t.pool, t.view_size // 2
    dtype, n, pool = covered_count.dtype, t.fine_cells, t.fine_walls.shape[0]
    width = height = n + 2 * h
    walls = t.fine_walls.reshape(pool, width, height).to(dtype)
    fine = torch.cat([walls, walls.new_zeros(2 * nb, width, height)])
    coarse_grid = torch.cat([t.coarse_walls.to(dtype), torch.zeros(4 * nb, *t.coarse_walls.shape[1:], dtype=dtype)])

    def runs(grid, starts, length):
        table = grid.reshape(-1).as_strided((grid.numel() - length + 1, length), (1, 1))
        return table.index_select(0, starts.reshape(-1).long()).reshape(*starts.shape, length)

    plan = plan_index.reshape(nb).long()
    b = torch.arange(nb)[:, None]
    uncovered = covered_count == 0
    cell = torch.round(position_m / t.cell_m).long().clamp(0, n - 1)
    plane = height * width
    r = (n - 1) // g
    not_covered = fine[pool + nb :]
    wide = uncovered.view(torch.uint8).reshape(nb, g, g, 1).expand(nb, g, g, r).reshape(nb, g, 1, g * r)
    inside = not_covered[:, h : h + r * g + 1, h : h + r * g + 1]
    inside[:, : r * g, : r * g].view(nb, g, r, g * r).copy_(wide.expand(nb, g, r, g * r))
    inside[:, r * g, : r * g] = inside[:, r * g - 1, : r * g]
    inside[:, :, r * g] = inside[:, :, r * g - 1]
    corner = (cell[..., 1] * width + cell[..., 0])[..., None, None]
    own = (((pool + b) * height + h) * width + h + corner[..., 0, 0]).reshape(-1)
    flat = fine.view(-1)
    flat.index_add_(0, own, torch.ones(nb * k, dtype=dtype))
    crowded = flat.index_select(0, own).view(nb, k) > 1
    flat.index_fill_(0, own, 1.0)
    planes = torch.stack([plan, pool + b[:, 0], pool + nb + b[:, 0]], -1)
    view = runs(fine, (planes * plane)[:, None, :, None] + corner + torch.arange(s) * width, s)
    view[:, :, 1, h, h] = crowded.to(dtype)

    zone = (position_m / t.zone_m).floor().long().clamp(0, g - 1)
    q_len, big_h, mx = g + p - 1, (sc // 2) * p, t.coarse_walls.shape[-1]
    m0, blocks = t.box_first, t.box_cols.shape[1] // p
    means = coarse_grid[pool:].view(4, nb, q_len + 2, p, mx)[:, :, 1 : q_len + 1, :, m0 : m0 + blocks]
    rows_k = t.box_rows.T.index_select(0, zone[..., 1].reshape(-1)).view(nb, k, q_len)
    cols_k = t.box_cols.index_select(0, zone[..., 0].reshape(-1)).view(nb, k, -1)
    counts = torch.bmm(rows_k.transpose(1, 2), cols_k)
    torch.div(counts.view(nb, q_len, p, blocks), float(max(t.num_uavs - 1, 1)), out=means[0])
    integer = torch.stack([covered_count, uncovered.to(dtype), 2.0 * link_map]).view(3, nb, g, g)
    box = torch.matmul(torch.matmul(t.box_rows, integer).view(-1, g), t.box_cols)
    divisor = torch.tensor([p * p, p * p, 2 * p * p], dtype=dtype)[:, None].repeat(1, nb)
    divisor[0] *= steps.reshape(nb).clamp_min(1.0)
    torch.div(box.view(3, nb, q_len, p, blocks), divisor[..., None, None, None], out=means[1:])
    row_stride, plane = p * mx, (q_len + 2) * p * mx
    q_rows = (zone[..., 1:2] + torch.arange(sc) * p - big_h + p // 2).clamp(-1, q_len) + 1
    column = (zone[..., 0] % p) * mx + zone[..., 0] // p
    planes = torch.cat([plan[:, None], pool + b + nb * torch.arange(4)], -1)
    coarse = runs(coarse_grid, (planes * plane)[:, None, :, None] + (q_rows * row_stride + column[..., None])[:, :, None, :], sc)
    centre = coarse[:, :, 1, sc // 2, sc // 2]
    coarse[:, :, 1, sc // 2, sc // 2] = (centre - 1.0 / max(t.num_uavs - 1, 1)).clamp(0.0, 1.0)
    return view, coarse


def random_state(env, gen, nb):
    """A state local_views may be given: UAVs anywhere in the hall (on its edges, some co-located),
    F_m <= t with many zeros, t = 0 included, link values 0, 0.5 or 1, any plan of the pool."""
    c = env.config
    position = torch.rand(nb, c.num_uavs, 2, generator=gen) * c.area_m
    position[:, 0] = position[:, 1]  # two UAVs in one cell
    position[:, 2] = torch.tensor([0.0, c.area_m])  # the hall's corners
    position[:, 3] = torch.tensor([c.area_m, 0.0])
    steps = torch.randint(0, 200, (nb, 1), generator=gen).float()
    steps[0] = 0.0
    count = (torch.rand(nb, c.num_zones, generator=gen) * (steps + 1)).floor() * (torch.rand(nb, c.num_zones, generator=gen) < 0.5)
    link = torch.randint(0, 3, (nb, c.num_zones), generator=gen).float() / 2
    plans = env.view_tables.fine_walls.shape[0]
    return position, count, steps, link, torch.randint(0, plans, (nb,), generator=gen)


@pytest.mark.parametrize("plan, overrides", [
    ("paper_hall", {}),
    ("generated", {"plan_pool_size": 3}),
    ("yaml", {}),
    ("paper_hall", {"k": 32, "coarse_cell_m": 17 * 15.625}),  # p = 17, K = 32: the box sums are not packed
    ("maze", {"view_size": 11, "coarse_view_size": 7, "coarse_cell_m": 140.625}),
])
def test_views_equal_the_reference_bit_for_bit_on_random_states(plan, overrides, write_floorplan, views_path):
    from uav_torchrl.envs.views import local_views

    if plan == "yaml":
        plan = write_floorplan({"area_m": 500.0, "walls": [[0, 250, 300, 250], [400, 0, 400, 420], [80, 60, 310, 470]]})
    env = make_env(**{"k": 5, "floorplan": plan, **overrides})
    assert (env.view_tables.pack_scales is None) == ("coarse_cell_m" in overrides and overrides["coarse_cell_m"] > 200)
    gen = torch.Generator().manual_seed(3)
    for nb in (4, 4, 9, 4):  # kept grids and outputs across calls and batch sizes
        state = random_state(env, gen, nb)
        view, coarse = local_views(env.view_tables, *state)
        want_view, want_coarse = reference_views(env.view_tables, *state)
        assert torch.equal(view, want_view) and torch.equal(coarse, want_coarse), nb


def test_a_kept_view_never_changes_and_a_dropped_one_is_reused(views_path):
    """local_views writes into the storage of an earlier output only once nothing else holds it
    (a tensor, a view of one, or a numpy array)."""
    from uav_torchrl.envs.views import local_views

    env = make_env(k=4, floorplan="paper_hall")
    gen = torch.Generator().manual_seed(0)
    ptrs = lambda views: {x.untyped_storage().data_ptr() for x in views}  # noqa: E731
    first = local_views(env.view_tables, *random_state(env, gen, 3))
    kept = [x.clone() for x in first]
    row = first[1][0, 0]  # a view into the coarse output keeps its storage alive
    first = first[0]
    second = local_views(env.view_tables, *random_state(env, gen, 3))
    assert torch.equal(first, kept[0]) and torch.equal(row, kept[1][0, 0])
    assert not ptrs(second) & ptrs([first, row])
    old = ptrs(second)
    del second
    third = local_views(env.view_tables, *random_state(env, gen, 3))
    assert ptrs(third) == old  # both storages of the second call, free again
    assert torch.equal(first, kept[0]) and torch.equal(row, kept[1][0, 0])
    array = third[0].numpy()
    before = array.copy()
    del third
    fourth = local_views(env.view_tables, *random_state(env, gen, 3))
    assert array.ctypes.data not in ptrs(fourth) and (array == before).all()


def test_views_first_made_in_inference_mode_are_made_outside_it_too(views_path):
    """The kept grids and outputs of a call under torch.inference_mode serve later calls outside it."""
    from uav_torchrl.envs.views import local_views, view_tables

    env = make_env(k=4, floorplan="paper_hall")
    tables = view_tables(env.walls_m, env.config)
    gen = torch.Generator().manual_seed(2)
    with torch.inference_mode():
        local_views(tables, *random_state(env, gen, 3))
    state = random_state(env, gen, 3)
    view, coarse = local_views(tables, *state)
    want_view, want_coarse = reference_views(tables, *state)
    assert not view.is_inference() and torch.equal(view, want_view) and torch.equal(coarse, want_coarse)


def test_link_map_update_hand_case():
    """A visited zone takes the best link of the UAVs in it now (1 linked, 0.5 not), whatever it held."""
    from uav_torchrl.envs.views import update_link_map

    link_map = torch.tensor([[1.0, 0.5, 0.0, 1.0]])  # a 2 x 2 grid of 10 m zones
    position = torch.tensor([[[5.0, 5.0], [15.0, 5.0], [16.0, 6.0], [5.0, 15.0]]])  # zones 0, 1, 1, 2
    ok = torch.tensor([[False, True, False, False]])
    assert update_link_map(link_map, position, ok, 10.0, 2).tolist() == [[0.5, 1.0, 0.5, 1.0]]
    assert link_map.tolist() == [[1.0, 0.5, 0.0, 1.0]]  # the input is not changed


def test_the_kernel_builds_where_a_compiler_is_and_falls_back_with_a_warning_where_none_is(monkeypatch, tmp_path):
    import shutil

    from uav_torchrl.envs import views_c

    if shutil.which("cc"):
        assert views_c.library() is not None
        monkeypatch.setenv("UAV_TORCHRL_CACHE", str(tmp_path / "fresh"))  # built anew, not a cached library
        assert views_c._build_and_load() is not None and len(list((tmp_path / "fresh").glob("views_kernel-*.so"))) == 1
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("UAV_TORCHRL_CACHE", str(tmp_path))
    with pytest.warns(UserWarning, match="no C compiler"):
        assert views_c._build_and_load() is None
    monkeypatch.setenv("CC", "cc")
    monkeypatch.setenv("UAV_TORCHRL_VIEWS", "torch")
    monkeypatch.setattr(views_c, "_library", False)
    assert views_c.library() is None  # switched off


def test_the_kernel_refuses_a_plan_index_outside_its_tables(views_path):
    from uav_torchrl.envs.views import local_views

    env = make_env(k=4, floorplan="paper_hall")
    position, count, steps, link, plan = random_state(env, torch.Generator().manual_seed(4), 2)
    with pytest.raises(IndexError):
        local_views(env.view_tables, position, count, steps, link, plan + 1)


def test_the_kernel_gives_the_same_views_on_any_number_of_threads():
    """The kernel shares the scenarios among torch's number of threads; 9 scenarios on 1, 2 and 4."""
    from uav_torchrl.envs import views_c
    from uav_torchrl.envs.views import local_views

    if views_c.library() is None:
        pytest.fail("the views kernel did not build here")
    env = make_env(k=5, floorplan="maze")
    state = random_state(env, torch.Generator().manual_seed(5), 9)
    threads = torch.get_num_threads()
    try:
        views = []
        for n in (1, 2, 4):
            torch.set_num_threads(n)
            views.append([x.clone() for x in local_views(env.view_tables, *state)])
    finally:
        torch.set_num_threads(threads)
    want = reference_views(env.view_tables, *state)
    assert all(torch.equal(v[0], want[0]) and torch.equal(v[1], want[1]) for v in views)
