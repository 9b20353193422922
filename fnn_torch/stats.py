"""Exact binomial tails: the one-sided tests that selection and the statistical tests judge outcomes by."""

from __future__ import annotations

import math

import numpy as np


def binomial_sf(k: int, n: int, p: float) -> float:
    """P(X > k) for X ~ Binomial(n, p)."""
    return 1.0 - sum(math.comb(n, i) * p**i * (1.0 - p) ** (n - i) for i in range(k + 1))


def sign_test_worse(a, b) -> float:
    """One-sided paired sign test (McNemar's exact test): the p-value of "a fails more often than b", from the
    flights where exactly one of them failed (a and b boolean arrays over the same flights)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    only_a, only_b = int((a & ~b).sum()), int((b & ~a).sum())
    n = only_a + only_b
    return 1.0 if n == 0 else binomial_sf(only_a - 1, n, 0.5)  # P(X >= only_a) under no difference
