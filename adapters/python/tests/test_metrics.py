"""The metric formulas against hand computations (VLN-CE definitions, the same edge
cases as crates/navi-episodes/src/metrics.rs)."""

import math

import pytest

from conftest import GOAL, GRID, START
from navi_adapter.metrics import dtw, episode_metrics, ndtw, path_length


def test_path_length_sums_euclidean_steps():
    assert path_length([(0, 0, 0), (3, 0, 4), (3, 0, 4), (3, 1, 4)]) == pytest.approx(6.0)
    assert path_length([(1, 2, 3)]) == 0.0


def test_dtw_by_hand():
    a = [(0, 0, 0), (1, 0, 0)]
    b = [(0, 0, 0), (1, 0, 0), (2, 0, 0)]
    # (0,0):0, (1,1):0, (1,2):1
    assert dtw(a, b) == pytest.approx(1.0)
    assert dtw([(0, 0, 0)], [(0, 0, 3), (0, 0, 4)]) == pytest.approx(7.0)
    assert dtw([], b) == math.inf


def test_ndtw_removes_consecutive_duplicates():
    ref = [(0, 0, 0), (1, 0, 0), (2, 0, 0)]
    p = [(0, 0, 0), (0, 0, 0), (1, 0, 0), (1, 0, 0)]
    assert ndtw(p, ref, 3.0) == pytest.approx(math.exp(-1.0 / (3 * 3.0)))
    assert ndtw(ref, ref, 3.0) == pytest.approx(1.0)


def line_geo(goal_x):
    return lambda p: abs(goal_x - p[0])


def test_success_spl_ndtw_by_hand():
    pos = [(float(x), 0.0, 0.0) for x in (0, 1, 2, 3, 4, 5)] + [(5.0, 0.0, 1.0)]
    ref = [(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (7.0, 0.0, 0.0)]
    m = episode_metrics(pos, True, ref, line_geo(7.0), 3.0, start_goal_geodesic=7.0)
    assert m.ne_m == pytest.approx(2.0)
    assert m.success and m.oracle_success and m.stop_called
    assert m.path_length_m == pytest.approx(6.0)
    # l = 7 > p = 6: SPL = 7 / 7
    assert m.spl == pytest.approx(1.0)
    assert m.steps == 6
    d = dtw(pos, ref)
    assert m.ndtw == pytest.approx(math.exp(-d / (3 * 3.0)))
    assert m.sdtw == pytest.approx(m.ndtw)


def test_spl_is_l_over_p_for_a_detour():
    pos = [(0.0, 0.0, 0.0), (0.0, 0.0, 2.0), (4.0, 0.0, 2.0), (4.0, 0.0, 0.0)]
    m = episode_metrics(pos, True, pos, line_geo(5.0), 3.0, start_goal_geodesic=5.0)
    # p = 2 + 4 + 2 = 8, l = 5
    assert m.success
    assert m.spl == pytest.approx(5.0 / 8.0)


def test_exactly_at_the_radius_is_a_failure():
    m = episode_metrics([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], True, [(0, 0, 0)], line_geo(4.0), 3.0)
    assert m.ne_m == 3.0
    assert not m.success and not m.oracle_success
    assert m.spl == 0.0 and m.sdtw == 0.0


def test_reaching_without_stop_is_oracle_success_only():
    pos = [(0.0, 0.0, 0.0), (5.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
    m = episode_metrics(pos, False, [(0, 0, 0)], line_geo(6.0), 3.0)
    assert m.oracle_success and not m.success
    assert m.spl == 0.0


def test_the_start_counts_for_oracle_success():
    m = episode_metrics([(0.0, 0.0, 0.0), (-9.0, 0.0, 0.0)], False, [(0, 0, 0)], line_geo(1.0), 3.0)
    assert m.oracle_success


def test_stopping_at_the_start():
    m = episode_metrics([(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)], True, [(0, 0, 0)], line_geo(8.0), 3.0)
    assert (m.spl, m.path_length_m, m.ne_m, m.steps) == (0.0, 0.0, 8.0, 1)
    assert not m.success


def test_spl_edge_cases():
    # l = p = 0 and success: SPL = S = 1
    m = episode_metrics([(0.0, 0.0, 0.0)], True, [(0, 0, 0)], lambda p: 0.0, 3.0)
    assert m.success and m.spl == 1.0 and m.steps == 0
    # l not finite: 0 even on success
    m = episode_metrics([(0.0, 0.0, 0.0)], True, [(0, 0, 0)], lambda p: 0.0, 3.0, start_goal_geodesic=math.inf)
    assert m.success and m.spl == 0.0


def test_without_reference_ndtw_is_not_computed():
    m = episode_metrics([(0.0, 0.0, 0.0)], True, [], lambda p: 1.0, 3.0)
    assert m.ndtw is None and m.sdtw is None


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        episode_metrics([], True, [(0, 0, 0)], lambda p: 0.0)
    with pytest.raises(ValueError):
        episode_metrics([(0.0, 0.0, 0.0)], True, [(0, 0, 0)], lambda p: 0.0, 0.0)
    with pytest.raises(ValueError):
        episode_metrics([(math.nan, 0.0, 0.0)], True, [(0, 0, 0)], lambda p: 0.0)


def hand_l_geodesic():
    # START -> GOAL around the inner corner (4.5, 1.5) of the L (point body): two
    # straight segments through the corner.
    c = (4.5, 1.5)
    return math.hypot(START[0] - c[0], START[2] - c[1]) + math.hypot(GOAL[0] - c[0], GOAL[2] - c[1])


def test_grid_geodesic_against_hand_computation():
    l = hand_l_geodesic()
    g = GRID.geodesic(START, GOAL)
    assert l - 0.01 <= g <= l * 1.01, (g, l)
    fast = GRID.geodesic_fast(START, GOAL)
    assert g <= fast <= g * (1 + GRID.FAST_OVERESTIMATE)
    # a straight line of sight is exact
    assert GRID.geodesic((1.0, 0.0, 0.75), (4.0, 0.0, 0.75)) == pytest.approx(3.0)
    # outside the map: unreachable
    assert GRID.geodesic((1.0, 0.0, 0.75), (1.0, 0.0, 5.0)) == math.inf


def test_grid_path_is_string_pulled():
    path = GRID.path(START, GOAL)
    assert path is not None and path[0] == (START[0], START[2]) and path[-1] == (GOAL[0], GOAL[2])
    length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(path, path[1:]))
    assert length <= hand_l_geodesic() * 1.03
    assert len(path) <= 5
