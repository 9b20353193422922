"""Grid cost-to-go in a plane of motion: shortest collision-free paths for metrics and for the teacher.

Bellman-Ford relaxation over a 16-neighbour stencil on a regular grid, solved by line sweeps, so the
path-length error against the true Euclidean shortest path is below 3 % plus one cell (Dijkstra 1959;
the 16-connected stencil as in grid path planning, e.g. Nash & Koenig 2013).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# 16-neighbour stencil: the 8 king moves and the 8 knight moves
_OFFSETS = np.array(
    [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1),
     (2, 1), (2, -1), (-2, 1), (-2, -1), (1, 2), (1, -2), (-1, 2), (-1, -2)]
)
_LENGTHS = np.hypot(_OFFSETS[:, 0], _OFFSETS[:, 1])

AXES = {"horizontal": (0, 1), "vertical": (0, 2)}  # which world axes span the plane


@dataclass(frozen=True)
class PlaneGrid:
    """A regular grid in the plane of motion. ``u`` and ``v`` are world axes (x, y) or (x, z)."""

    plane: str  # "horizontal" (x, y at fixed z) or "vertical" (x, z at fixed y)
    lo: tuple[float, float]  # (u0, v0) metres, centre of cell (0, 0)
    res_m: float
    shape: tuple[int, int]  # (nu, nv)
    fixed: float  # the world coordinate held fixed (z for horizontal, y for vertical)

    @classmethod
    def covering(cls, plane: str, lo3, hi3, fixed: float, res_m: float) -> PlaneGrid:
        if plane not in AXES:
            raise ValueError(f"plane must be one of {tuple(AXES)}, got {plane!r}")
        if res_m <= 0:
            raise ValueError(f"grid resolution must be > 0, got {res_m}")
        a, b = AXES[plane]
        lo = (float(lo3[a]), float(lo3[b]))
        shape = (int(np.ceil((hi3[a] - lo3[a]) / res_m)) + 1, int(np.ceil((hi3[b] - lo3[b]) / res_m)) + 1)
        return cls(plane, lo, float(res_m), shape, float(fixed))

    def points(self) -> np.ndarray:
        """World coordinates of every cell centre, (nu, nv, 3)."""
        a, b = AXES[self.plane]
        u = self.lo[0] + self.res_m * np.arange(self.shape[0])
        v = self.lo[1] + self.res_m * np.arange(self.shape[1])
        pts = np.full((*self.shape, 3), self.fixed)
        pts[..., a] = u[:, None]
        pts[..., b] = v[None, :]
        return pts

    def to_cell(self, pos) -> np.ndarray:
        """Nearest cell index (N, 2) of world positions (N, 3), clamped into the grid."""
        a, b = AXES[self.plane]
        pos = np.asarray(pos, dtype=float)
        uv = np.stack([pos[:, a] - self.lo[0], pos[:, b] - self.lo[1]], axis=-1) / self.res_m
        idx = np.rint(uv).astype(np.intp)
        return np.clip(idx, 0, np.array(self.shape) - 1)

    def to_world(self, cells, like) -> np.ndarray:
        """World positions (N, 3) of cells (N, 2); the off-plane coordinate is copied from ``like``."""
        a, b = AXES[self.plane]
        out = np.array(like, dtype=float, copy=True)
        out[:, a] = self.lo[0] + self.res_m * cells[:, 0]
        out[:, b] = self.lo[1] + self.res_m * cells[:, 1]
        return out


def cost_to_go(grid: PlaneGrid, clearance: np.ndarray, goal, hard_m: float, soft_m: float = 0.0,
               soft_weight: float = 0.0, max_cycles: int = 10_000) -> np.ndarray:
    """Travel cost from every cell to the goal cell, (nu, nv); +inf where unreachable or blocked.

    Parameters
    ----------
    grid : PlaneGrid
    clearance : (nu, nv) true clearance at each cell centre, metres (``World.clearance`` on ``grid.points()``)
    goal : (3,) world position of the goal
    hard_m : cells with clearance below this are blocked (the vehicle radius plus half a cell)
    soft_m, soft_weight : cells with clearance below ``soft_m`` cost (1 + soft_weight * (soft_m - c) / soft_m)
        per metre, so paths keep away from obstacles where there is room (0 gives pure shortest paths)
    max_cycles : bound on the sweep cycles (a cycle that changes nothing ends the solve)

    The Bellman fixed point cost(x) = min_k cost(x + o_k) + w_k(x) is reached by Gauss-Seidel line sweeps:
    rows in increasing then decreasing u, columns in increasing then decreasing v, each line updated at
    once from the lines already swept. A path that is monotone in one axis settles in one sweep, so a
    cycle or two suffice where a Jacobi wavefront needs one pass per cell of path length; the field is bit
    for bit the same, since every path sums its steps in the same order.
    """
    free = clearance >= hard_m
    weight = np.ones(grid.shape)
    if soft_m > 0 and soft_weight > 0:
        weight += soft_weight * np.clip((soft_m - clearance) / soft_m, 0.0, 1.0)
    weight = np.where(free, weight, np.inf)
    g = tuple(grid.to_cell(np.asarray(goal, dtype=float)[None])[0])
    nu, nv = grid.shape
    if not free[g]:
        return np.full(grid.shape, np.inf)
    pad = 2  # the stencil's reach: padded cells are +inf, so no step leaves the grid
    padded_w = np.full((nu + 2 * pad, nv + 2 * pad), np.inf)
    padded_w[pad:-pad, pad:-pad] = weight
    steps = []  # (du, dv, w) with w[x] the cost of the step from cell x to x + (du, dv)
    for (du, dv), length in zip(_OFFSETS, _LENGTHS, strict=True):
        nb = padded_w[pad + du: pad + du + nu, pad + dv: pad + dv + nv]
        steps.append((int(du), int(dv), 0.5 * (weight + nb) * length * grid.res_m))
    cost = np.full((nu + 2 * pad, nv + 2 * pad), np.inf)
    inner = cost[pad:-pad, pad:-pad]  # a view
    inner[g] = 0.0
    behind_u = {s: [t for t in steps if np.sign(t[0]) == -s] for s in (1, -1)}  # neighbours already swept
    behind_v = {s: [t for t in steps if np.sign(t[1]) == -s] for s in (1, -1)}
    for _ in range(max_cycles):
        before = inner.copy()
        for s in (1, -1):
            for i in range(nu) if s > 0 else range(nu - 1, -1, -1):
                row = cost[pad + i, pad:pad + nv]
                for du, dv, w in behind_u[s]:
                    np.minimum(row, cost[pad + i + du, pad + dv: pad + dv + nv] + w[i], out=row)
            for j in range(nv) if s > 0 else range(nv - 1, -1, -1):
                col = cost[pad:pad + nu, pad + j]
                for du, dv, w in behind_v[s]:
                    np.minimum(col, cost[pad + du: pad + du + nu, pad + j + dv] + w[:, j], out=col)
        if np.array_equal(before, inner):
            break
    return inner.copy()


def sample(grid: PlaneGrid, cost: np.ndarray, pos) -> np.ndarray:
    """Cost-to-go at world positions (N, 3), by nearest cell."""
    idx = grid.to_cell(pos)
    return cost[idx[:, 0], idx[:, 1]]


def descend(grid: PlaneGrid, cost: np.ndarray, pos, n_steps: int) -> np.ndarray:
    """Follow the cost field downhill ``n_steps`` moves from each position (N, 3); returns positions (N, 3).

    Each move goes to the cheapest of the 16 neighbours (a look-ahead point on the optimal path).
    """
    cells = grid.to_cell(pos)
    hi = np.array(grid.shape) - 1
    for _ in range(n_steps):
        nb = np.clip(cells[:, None, :] + _OFFSETS[None], 0, hi)  # (N, 16, 2)
        c = cost[nb[..., 0], nb[..., 1]]  # (N, 16)
        best = np.argmin(c, axis=1)
        better = c[np.arange(len(cells)), best] < cost[cells[:, 0], cells[:, 1]]
        cells = np.where(better[:, None], nb[np.arange(len(cells)), best], cells)
    return grid.to_world(cells, pos)
