"""The statistical tests' bounds from a stated rate, over the library's exact binomial tails (``fnn_torch.stats``)."""

from __future__ import annotations

from fnn_torch.stats import binomial_sf, sign_test_worse

__all__ = ["ALPHA", "binomial_sf", "bound", "sign_test_worse"]

ALPHA = 0.01  # the chance that a controller which meets a stated rate fails its bound


def bound(n: int, p0: float, alpha: float = ALPHA) -> int:
    """The smallest k with P(X > k | n, p0) <= alpha: "at most k of n" is the test of "rate <= p0"."""
    return next(k for k in range(n + 1) if binomial_sf(k, n, p0) <= alpha)
