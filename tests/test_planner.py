"""Tests for fnn_torch.sim.planner: the grid, cost-to-go against Euclidean distance, walls, blocked goals, descent."""

import math

import numpy as np
import pytest

from fnn_torch.sim.planner import PlaneGrid, cost_to_go, descend, sample
from fnn_torch.sim.world import Box, Environment, World

RES = 2.0


def grid(plane="horizontal", lo=(0.0, 0.0, 0.0), hi=(100.0, 60.0, 40.0), fixed=10.0, res=RES):
    return PlaneGrid.covering(plane, lo, hi, fixed, res)


def clearance_of(g: PlaneGrid, *obstacles) -> np.ndarray:
    pts = g.points()
    w = World.single(Environment(tuple(obstacles)))
    return w.clearance(0, pts.reshape(-1, 3)).reshape(g.shape)


# ---- the grid ----------------------------------------------------------------------------------------------


def test_grid_covers_the_bounds():
    g = grid()
    assert g.shape == (51, 31)
    pts = g.points()
    assert pts.shape == (51, 31, 3)
    assert pts[0, 0] == pytest.approx([0.0, 0.0, 10.0])
    assert pts[-1, -1] == pytest.approx([100.0, 60.0, 10.0])
    gv = grid("vertical", fixed=5.0)
    assert gv.shape == (51, 21)
    assert gv.points()[3, 4] == pytest.approx([6.0, 5.0, 8.0])  # (x, z) plane at y = 5


def test_grid_cells_round_trip_and_clamp():
    g = grid()
    pos = np.array([[10.9, 20.2, 99.0], [-50.0, 500.0, 0.0]])
    cells = g.to_cell(pos)
    assert cells.tolist() == [[5, 10], [0, 30]]
    back = g.to_world(cells, pos)
    assert back == pytest.approx(np.array([[10.0, 20.0, 99.0], [0.0, 60.0, 0.0]]))  # off-plane z copied


def test_grid_validation():
    with pytest.raises(ValueError, match="plane must be one of"):
        PlaneGrid.covering("free", (0, 0, 0), (1, 1, 1), 0.0, 1.0)
    with pytest.raises(ValueError, match="grid resolution must be > 0"):
        PlaneGrid.covering("horizontal", (0, 0, 0), (1, 1, 1), 0.0, 0.0)


# ---- cost-to-go --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def open_field():
    g = grid(hi=(200.0, 120.0, 40.0))
    goal = np.array([130.0, 46.0, 10.0])  # a cell centre
    cost = cost_to_go(g, np.full(g.shape, np.inf), goal, hard_m=2.0)
    return g, goal, cost


def test_empty_grid_cost_is_euclidean_within_3_percent_plus_a_cell(open_field):
    g, goal, cost = open_field
    d = np.linalg.norm(g.points() - goal, axis=-1)
    assert np.isfinite(cost).all()
    assert np.all(cost <= 1.03 * d + RES)
    assert np.all(cost >= d - 1e-9)  # grid paths are never shorter than the straight line
    assert cost[g.to_cell(goal[None])[0][0], g.to_cell(goal[None])[0][1]] == 0.0


def test_stencil_directions_are_exact(open_field):
    g, goal, cost = open_field
    gi, gj = g.to_cell(goal[None])[0]
    assert cost[gi - 10, gj] == pytest.approx(10 * RES)  # straight
    assert cost[gi - 10, gj - 10] == pytest.approx(10 * math.sqrt(2) * RES)  # diagonal
    assert cost[gi - 20, gj - 10] == pytest.approx(10 * math.sqrt(5) * RES)  # knight
    assert cost[gi + 10, gj + 20] == pytest.approx(10 * math.sqrt(5) * RES)


def test_blocked_goal_is_unreachable_everywhere():
    g = grid()
    clear = clearance_of(g, Box((40.0, 20.0, 0.0), (60.0, 40.0, 20.0)))
    cost = cost_to_go(g, clear, (50.0, 30.0, 10.0), hard_m=2.0)
    assert np.all(np.isinf(cost))


def test_blocked_cells_are_infinite():
    g = grid()
    clear = clearance_of(g, Box((40.0, 20.0, 0.0), (60.0, 40.0, 20.0)))
    cost = cost_to_go(g, clear, (90.0, 30.0, 10.0), hard_m=2.0)
    assert np.all(np.isinf(cost[clear < 2.0]))
    assert np.all(np.isfinite(cost[clear >= 2.0]))


def test_wall_forces_the_path_around():
    g = grid()
    start, goal = np.array([[10.0, 30.0, 10.0]]), np.array([90.0, 30.0, 10.0])
    clear = clearance_of(g, Box((49.0, 10.0, 0.0), (51.0, 50.0, 20.0)))
    cost = float(sample(g, cost_to_go(g, clear, goal, hard_m=2.0), start)[0])
    # round the grown wall end (x 47..53, up to y = 52): two legs to the corner plus its width
    detour = 2 * math.hypot(37.0, 22.0) + 6.0
    assert cost > 80.0 + 10.0
    assert cost == pytest.approx(detour, rel=0.03, abs=RES)


def test_a_wall_across_the_whole_grid_disconnects():
    g = grid()
    clear = clearance_of(g, Box((49.0, -10.0, 0.0), (51.0, 70.0, 20.0)))
    cost = cost_to_go(g, clear, (90.0, 30.0, 10.0), hard_m=2.0)
    assert np.all(np.isinf(cost[:20]))  # x < 40: the far side
    assert np.all(np.isfinite(cost[30:]))


def test_soft_clearance_raises_cost_near_obstacles_only():
    g = grid()
    clear = clearance_of(g, Box((49.0, 0.0, 0.0), (51.0, 10.0, 20.0)))
    goal = (90.0, 50.0, 10.0)
    hard = cost_to_go(g, clear, goal, hard_m=2.0)
    soft = cost_to_go(g, clear, goal, hard_m=2.0, soft_m=10.0, soft_weight=4.0)
    free = np.isfinite(hard)
    assert np.all(soft[free] >= hard[free] - 1e-9)
    assert np.array_equal(np.isinf(soft), np.isinf(hard))
    # far from the obstacle, a straight run to the goal is unchanged
    i, j = g.to_cell(np.array([[90.0, 40.0, 10.0]]))[0]
    assert soft[i, j] == pytest.approx(hard[i, j])
    near = g.to_cell(np.array([[46.0, 14.0, 10.0]]))[0]
    assert soft[near[0], near[1]] > hard[near[0], near[1]]


def test_vertical_plane_cost_uses_x_and_z():
    g = grid("vertical", hi=(100.0, 60.0, 40.0), fixed=30.0)
    clear = clearance_of(g, Box((49.0, 0.0, -5.0), (51.0, 60.0, 30.0)))  # a low wall, 10 m of water above it
    cost = cost_to_go(g, clear, (90.0, 30.0, 10.0), hard_m=2.0)
    c = float(sample(g, cost, np.array([[10.0, 30.0, 10.0]]))[0])
    over = 2 * math.hypot(37.0, 22.0) + 6.0  # over the grown top at z = 32
    assert c == pytest.approx(over, rel=0.03, abs=RES)


# ---- descent -----------------------------------------------------------------------------------------------


def test_descend_moves_downhill_to_the_goal():
    g = grid()
    clear = clearance_of(g, Box((49.0, 10.0, 0.0), (51.0, 50.0, 20.0)))
    goal = np.array([90.0, 30.0, 10.0])
    cost = cost_to_go(g, clear, goal, hard_m=2.0)
    pos = np.array([[10.0, 30.0, 10.0], [30.0, 5.0, 10.0]])
    prev = sample(g, cost, pos)
    for _ in range(60):
        nxt = descend(g, cost, pos, 1)
        c = sample(g, cost, nxt)
        moved = np.any(nxt != pos, axis=1)
        assert np.all(c[moved] < prev[moved])  # every move is strictly downhill
        assert np.all(~moved == (prev == 0.0))  # only the goal is a fixed point
        assert np.all(clear[tuple(g.to_cell(nxt).T)] >= 2.0)  # never into a blocked cell
        pos, prev = nxt, c
    assert pos == pytest.approx(np.tile(goal, (2, 1)))
    # n_steps moves at once equal n single moves
    start = np.array([[10.0, 30.0, 10.0]])
    one_by_one = start
    for _ in range(7):
        one_by_one = descend(g, cost, one_by_one, 1)
    assert descend(g, cost, start, 7) == pytest.approx(one_by_one)


def test_descend_keeps_the_off_plane_coordinate():
    g = grid()
    cost = cost_to_go(g, np.full(g.shape, np.inf), (90.0, 30.0, 10.0), hard_m=2.0)
    out = descend(g, cost, np.array([[10.0, 30.0, 17.5]]), 3)
    assert out[0, 2] == 17.5
    # the cheapest neighbour is the farthest one along the way: three knight moves of 2 cells in x
    assert out[0, 0] == pytest.approx(22.0)
    assert abs(out[0, 1] - 30.0) <= RES
