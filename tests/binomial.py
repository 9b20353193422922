"""Exact binomial tails for the statistical tests: bounds from a stated rate, and the paired sign test."""

from __future__ import annotations

import math

import numpy as np

ALPHA = 0.01  # the chance that a controller which meets a stated rate fails its bound


def binomial_sf(k: int, n: int, p: float) -> float:
    """P(X > k) for X ~ Binomial(n, p)."""
    return 1.0 - sum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k + 1))


def bound(n: int, p0: float, alpha: float = ALPHA) -> int:
    """The smallest k with P(X > k | n, p0) <= alpha: "at most k of n" is the test of "rate <= p0"."""
    return next(k for k in range(n + 1) if binomial_sf(k, n, p0) <= alpha)


def sign_test_worse(a, b) -> float:
    """One-sided paired sign test (McNemar's exact test): the p-value of "a fails more often than b", from the
    flights where exactly one of them failed (a and b boolean arrays over the same flights)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    only_a, only_b = int((a & ~b).sum()), int((b & ~a).sum())
    n = only_a + only_b
    return 1.0 if n == 0 else binomial_sf(only_a - 1, n, 0.5)  # P(X >= only_a) under no difference
