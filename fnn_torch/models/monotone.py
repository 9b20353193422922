"""Monotone consequent grids: exact projection (Dykstra over per-axis isotonic regressions) and a safe minorant.

A zero-order network over the full rule grid is monotone in an input when its consequents, reshaped to the
grid (n_mfs_1, ..., n_mfs_d, n_out), are monotone along that input's axis (and its MFs are ordered, see
``FuzzyNeuralNetwork.monotone_violation``). ``project`` finds the nearest such grid in the least-squares
sense, which is what a constrained fit needs; ``minorant`` is the largest grid below the given one that is
monotone, an exact and conservative finish (an output is only ever lowered) for the small residual the
iterative projection leaves. Numpy, float64.
"""

from __future__ import annotations

import numpy as np


def isotonic(x: np.ndarray, axis: int) -> np.ndarray:
    """Least-squares non-decreasing fit along ``axis`` (exact, unweighted): the min-max formula
    y_j = max_{a <= j} min_{b >= j} mean(x_a .. x_b), vectorised over the other axes (axes are short)."""
    x = np.moveaxis(x, axis, -1)
    m = x.shape[-1]
    cs = np.concatenate([np.zeros((*x.shape[:-1], 1)), np.cumsum(x, axis=-1)], axis=-1)
    out = np.empty_like(x)
    for j in range(m):
        lower = None
        for a in range(j + 1):
            upper = np.min(np.stack([(cs[..., b + 1] - cs[..., a]) / (b + 1 - a) for b in range(j, m)]), axis=0)
            lower = upper if lower is None else np.maximum(lower, upper)
        out[..., j] = lower
    return np.moveaxis(out, -1, axis)


def _isotonic_signed(g: np.ndarray, axis: int, sign: int) -> np.ndarray:
    """``isotonic`` along ``axis``, non-increasing where ``sign`` < 0."""
    if sign > 0:
        return isotonic(g, axis)
    return np.flip(isotonic(np.flip(g, axis), axis), axis)


def project(grid: np.ndarray, signs, sweeps: int = 20) -> np.ndarray:
    """The grid (approximately, ``sweeps`` rounds of Dykstra's algorithm) nearest to ``grid`` that is
    non-decreasing along each axis i with signs[i] = +1 and non-increasing where signs[i] = -1."""
    axes = [(i, s) for i, s in enumerate(signs) if s]
    x = np.array(grid, dtype=float)
    if not axes:
        return x
    if len(axes) == 1:
        return np.ascontiguousarray(_isotonic_signed(x, *axes[0]))
    corr = [np.zeros_like(x) for _ in axes]
    for _ in range(sweeps):
        for k, (i, s) in enumerate(axes):
            y = _isotonic_signed(x + corr[k], i, s)
            corr[k] = x + corr[k] - y
            x = y
    return np.ascontiguousarray(x)


def minorant(grid: np.ndarray, signs) -> np.ndarray:
    """The largest grid <= ``grid`` that is monotone as ``signs`` asks (running minima along each axis)."""
    g = np.array(grid, dtype=float)
    for i, s in enumerate(signs):
        if s > 0:  # g(j) <- min over k >= j
            g = np.flip(np.minimum.accumulate(np.flip(g, i), axis=i), i)
        elif s < 0:  # g(j) <- min over k <= j
            g = np.minimum.accumulate(g, axis=i)
    return np.ascontiguousarray(g)


def monotone_lstsq(gram: np.ndarray, rhs: np.ndarray, shape: tuple, signs, iterations: int = 30,
                   sweeps: int = 5) -> np.ndarray:
    """argmin_w 1/2 w'Gw - rhs'w over monotone grids (FISTA, projected), as a (P, n_out) array.

    ``gram`` (P, P) and ``rhs`` (P, n_out) are the normal equations of the least-squares fit; ``shape`` is
    the grid shape (n_mfs..., n_out) with P = prod(n_mfs). It starts from the unconstrained solution,
    projected (measured on the speed network: within 2 % of the loss that 300 iterations of 20 sweeps
    reach, in 70 ms).
    """
    step = 1.0 / max(float(np.linalg.eigvalsh(gram).max()), 1e-12)

    def proj(w):
        return project(w.reshape(shape), signs, sweeps).reshape(w.shape)

    w = proj(np.linalg.lstsq(gram, rhs, rcond=None)[0])
    z, t = w.copy(), 1.0
    for _ in range(iterations):
        w_next = proj(z - step * (gram @ z - rhs))
        t_next = (1 + np.sqrt(1 + 4 * t * t)) / 2
        z = w_next + (t - 1) / t_next * (w_next - w)
        w, t = w_next, t_next
    return minorant(w.reshape(shape), signs).reshape(w.shape)
