"""reach.geometry: intersection indicator laws, soundness of swept regions, grids; bad grids."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from reach import Arc, Body, Line, Path, PathGrid, ReachConfigError, Regions, RoadGrid, intersection_indicator, swept_regions

PROPS = hsettings(derandomize=True, deadline=None, max_examples=30)
CURVED = Path.from_pieces((0.0, 0.0), 0.0, [Line(20.0), Arc(9.5, np.pi / 2, "right"), Line(20.0), Arc(15.5, 2.0, "left")])


def random_regions(seed: int, n: int, k: int) -> Regions:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0.0, 10.0, size=(n, k, 2))
    size = rng.uniform(0.0, 3.0, size=(n, k, 2))
    return Regions(np.concatenate([lo, lo + size], axis=-1))


@PROPS
@given(st.integers(0, 2**31), st.integers(1, 20), st.integers(1, 20), st.integers(1, 4), st.integers(1, 4))
def test_indicator_is_symmetric_and_matches_brute_force(seed: int, n_a: int, n_b: int, k_a: int, k_b: int) -> None:
    a, b = random_regions(seed, n_a, k_a), random_regions(seed + 1, n_b, k_b)
    ind = intersection_indicator(a, b).toarray()
    np.testing.assert_array_equal(ind, intersection_indicator(b, a).toarray().T)
    brute = np.zeros((n_a, n_b))
    for i in range(n_a):
        for j in range(n_b):
            for p in a.boxes_m[i]:
                for q in b.boxes_m[j]:
                    if p[0] < q[2] and q[0] < p[2] and p[1] < q[3] and q[1] < p[3]:
                        brute[i, j] = 1.0
    np.testing.assert_array_equal(ind, brute)


def test_touching_boxes_do_not_intersect() -> None:
    a = Regions(np.array([[0.0, 0.0, 1.0, 1.0]]))
    b = Regions(np.array([[1.0, 0.0, 2.0, 1.0], [0.999, 0.5, 2.0, 1.0]]))
    np.testing.assert_array_equal(intersection_indicator(a, b).toarray(), [[0.0, 1.0]])


@pytest.mark.parametrize("body", [Body(2.0, 1.0), Body(4.0, 2.0), None])
def test_swept_regions_contain_every_body_point(body: Body | None) -> None:
    rng = np.random.default_rng(3)
    s_edges = np.arange(0.0, CURVED.length_m - 5.0, 5.0)
    d_lo, d_hi = -1.75, -1.25
    regions = swept_regions(CURVED, s_edges, s_edges + 5.0, d_lo, d_hi, body=body)
    n = 20_000
    cell = rng.integers(s_edges.size, size=n)
    s = s_edges[cell] + rng.uniform(0.0, 5.0, size=n)
    d = rng.uniform(d_lo, d_hi, size=n)
    centre = CURVED.point(s, d)
    _, heading = CURVED.pose(s)
    if body is None:
        pts = centre
    else:
        a = rng.uniform(-0.5, 0.5, size=n) * body.length_m
        b = rng.uniform(-0.5, 0.5, size=n) * body.width_m
        a[:100], b[:100] = 0.5 * body.length_m, -0.5 * body.width_m  # corners
        pts = centre + np.stack([a * np.cos(heading) - b * np.sin(heading), a * np.sin(heading) + b * np.cos(heading)], 1)
    boxes = regions.boxes_m[cell]  # (n, k, 4)
    inside = (
        (boxes[..., 0] <= pts[:, None, 0]) & (pts[:, None, 0] <= boxes[..., 2])
        & (boxes[..., 1] <= pts[:, None, 1]) & (pts[:, None, 1] <= boxes[..., 3])
    ).any(axis=1)
    assert inside.all()


def test_highway_grid_is_the_papers() -> None:
    grid = RoadGrid.highway()
    assert grid.shape == (11, 39) and grid.n_x * grid.n_y == 429
    boxes = grid.cell_boxes()
    np.testing.assert_allclose(boxes[0], [0.0, -11.0, 3.5, -9.0])
    np.testing.assert_allclose(boxes[5 * 39 + 2], [7.0, -1.0, 10.5, 1.0])  # row 5 is the centre lane's middle
    ego = grid.body_regions(Body(3.5, 2.0)).boxes_m[5 * 39 + 2, 0]
    np.testing.assert_allclose(ego, [5.25, -2.0, 12.25, 2.0])


def test_path_grid_cells_follow_the_path() -> None:
    grid = PathGrid(CURVED, (0.0, 40.0), (-3.0, 3.0), 4.0, 2.0)
    assert grid.shape == (3, 10)
    boxes = grid.regions().boxes_m
    centre = CURVED.point(22.0, 0.0)  # middle row, column 5 (s in [20, 24])
    box = boxes[1 * 10 + 5]
    assert np.any((box[:, 0] <= centre[0]) & (centre[0] <= box[:, 2]) & (box[:, 1] <= centre[1]) & (centre[1] <= box[:, 3]))


def test_inconsistent_grid_cell_sizes_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"cell_x_m = 3.0: expected a cell size that divides the range 10"):
        RoadGrid((0.0, 10.0), (0.0, 10.0), 3.0, 2.0)
    with pytest.raises(ReachConfigError, match=r"cell_y_m = 4.0"):
        RoadGrid((0.0, 10.0), (-11.0, 11.0), 2.0, 4.0)
    with pytest.raises(ReachConfigError, match=r"dd_m = 2.5"):
        PathGrid(CURVED, (0.0, 40.0), (-3.0, 3.0), 4.0, 2.5)
    with pytest.raises(ReachConfigError, match=r"s_range_m = \(0.0, 500.0\): expected a range within"):
        PathGrid(CURVED, (0.0, 500.0), (-3.0, 3.0), 4.0, 2.0)


def test_bad_regions_are_rejected() -> None:
    with pytest.raises(ReachConfigError, match=r"boxes_m = 'reversed box'"):
        Regions(np.array([[1.0, 0.0, 0.0, 1.0]]))
    with pytest.raises(ReachConfigError, match=r"boxes_m = \(2, 1, 3\): expected finite boxes"):
        Regions(np.zeros((2, 3)))


def test_plan_occupancy_is_the_share_of_time_per_cell() -> None:
    grid = PathGrid(CURVED, (0.0, 40.0), (-3.0, 3.0), 4.0, 2.0)
    p = grid.plan_occupancy(np.array([[1.0, 2.0, 5.0, 6.0], [38.0, 39.0, 41.0, 45.0]]))
    assert p[0, 10] == 0.5 and p[0, 11] == 0.5  # middle row, columns 0 and 1
    assert p[1, 19] == 0.5 and p[1].sum() == 0.5  # half of the instants beyond the grid
    assert grid.cell_of(1.0, -2.5) == 0 and grid.cell_of(1.0, 3.5) == -1
    with pytest.raises(ReachConfigError, match=r"s_m = \(3,\): expected shape \(n_steps, n_instants\)"):
        grid.plan_occupancy(np.zeros(3))
