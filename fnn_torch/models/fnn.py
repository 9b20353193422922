"""The generic five-layer adaptive fuzzy neural network (ANFIS-like): memberships eq. (8), loss eq. (9).

Layer 1 passes the inputs on, layer 2 fuzzifies them with Gaussian MFs mu = exp(-(x - c)^2 / sigma^2)
(eq. 8), layers 3-4 fire and normalise the rules, layer 5 defuzzifies with the consequent weights w.
Trained on E = 1/2 (target - output)^2 (eq. 9) with separate rates eta_w, eta_c, eta_sigma (eq. 10-12),
see ``fnn_torch.training.fit``; hybrid least-squares learning follows Jang (1993).

Example
-------
>>> import torch
>>> from fnn_torch.models import FuzzyNeuralNetwork
>>> from fnn_torch.training import FitConfig, fit
>>> x = torch.rand(400, 2) * 6 - 3                                  # (N, 2) on [-3, 3]^2
>>> y = torch.sin(x[:, 0]) * torch.cos(x[:, 1])                     # (N,)
>>> net = FuzzyNeuralNetwork(n_mfs=(5, 5), ranges=((-3, 3), (-3, 3)))  # 25 rules, zero-order Sugeno
>>> result = fit(net, x, y, config=FitConfig(method="hybrid", epochs=30))
>>> result.best_val_loss < 0.1 * result.initial_val_loss
True
>>> net(torch.tensor([[1.0, 0.0]])).shape                           # (N, n_out)
torch.Size([1, 1])
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import nn

from fnn_torch.models import monotone
from fnn_torch.models.layers import Consequent, FuzzyRules, GaussianMembership, gaussian_crossing_sigma

MAX_GRID_RULES = 100_000  # a full grid beyond this is almost surely a mistake; pass explicit rules instead


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True)
class FNNConfig:
    """Structure and initialisation of a FuzzyNeuralNetwork; validated on construction."""

    n_mfs: tuple[int, ...]  # Gaussian MFs per input (each >= 1); inputs may differ
    ranges: tuple[tuple[float, float], ...]  # (lo, hi) per input: initial MF layout, sigma floor and clamp
    order: int = 0  # 0: zero-order Sugeno (the paper), consequent w_r; 1: first-order TSK, w_r . [x, 1]
    n_out: int = 1  # outputs sharing the rule base
    rules: tuple[tuple[int, ...], ...] | None = None  # None: full grid; else one MF index per input, -1 = any
    sigma_floor_frac: float = 0.01  # sigma >= this fraction of the input's range width, so a MF never collapses
    clamp_widths: float = 10.0  # inputs are clamped to [lo - k*width, hi + k*width]: finite in, finite out
    centres: tuple[tuple[float, ...], ...] | None = None  # initial c per input; None: evenly over the range
    sigmas: tuple[tuple[float, ...], ...] | None = None  # initial sigma per input; None: neighbours cross at 0.5
    # per input: +1 the output never falls as the input grows (on its range), -1 never rises, 0 free; None: free.
    # Enforced in training by ``FuzzyNeuralNetwork.project_`` (zero-order, full grid only).
    monotone: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        # Lists (YAML, OmegaConf) become tuples so the config stays hashable and immutable.
        n_mfs = tuple(self.n_mfs)
        if not n_mfs:
            raise ValueError("FNNConfig: n_mfs must name at least one input")
        for i, m in enumerate(n_mfs):
            if not _is_int(m) or m < 1:
                raise ValueError(f"FNNConfig: n_mfs[{i}] must be an int >= 1, got {m!r}")
        object.__setattr__(self, "n_mfs", n_mfs)
        n_in = len(n_mfs)

        ranges = tuple(tuple(r) for r in self.ranges)
        if len(ranges) != n_in:
            raise ValueError(f"FNNConfig: ranges has {len(ranges)} entries but n_mfs has {n_in} inputs")
        for i, r in enumerate(ranges):
            if len(r) != 2:
                raise ValueError(f"FNNConfig: ranges[{i}] must be a (lo, hi) pair, got {r!r}")
            lo, hi = float(r[0]), float(r[1])
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"FNNConfig: ranges[{i}]: lo and hi must be finite, got {r!r}")
            if not lo < hi:
                raise ValueError(f"FNNConfig: ranges[{i}]: lo must be < hi, got {r!r}")
        object.__setattr__(self, "ranges", tuple((float(lo), float(hi)) for lo, hi in ranges))

        if self.order not in (0, 1) or not _is_int(self.order):
            raise ValueError(f"FNNConfig: order must be 0 (Sugeno) or 1 (TSK), got {self.order!r}")
        if not _is_int(self.n_out) or self.n_out < 1:
            raise ValueError(f"FNNConfig: n_out must be an int >= 1, got {self.n_out!r}")
        if not (math.isfinite(self.sigma_floor_frac) and 0 < self.sigma_floor_frac < 1):
            raise ValueError(f"FNNConfig: sigma_floor_frac must be in (0, 1), got {self.sigma_floor_frac!r}")
        if not (math.isfinite(self.clamp_widths) and self.clamp_widths >= 0):
            raise ValueError(f"FNNConfig: clamp_widths must be a finite number >= 0, got {self.clamp_widths!r}")

        if self.rules is None:
            n_grid = math.prod(n_mfs)
            if n_grid > MAX_GRID_RULES:
                raise ValueError(
                    f"FNNConfig: the full grid over n_mfs={n_mfs} has {n_grid} rules (> {MAX_GRID_RULES}); "
                    "pass an explicit rules list"
                )
        else:
            self._check_rules(n_mfs)

        for name in ("centres", "sigmas"):
            if getattr(self, name) is not None:
                self._check_per_mf(name)
        if self.monotone is not None:
            self._check_monotone(n_mfs)

    def _check_monotone(self, n_mfs: tuple[int, ...]) -> None:
        mono = tuple(self.monotone)
        if len(mono) != len(n_mfs) or any(not _is_int(s) or s not in (-1, 0, 1) for s in mono):
            raise ValueError(f"FNNConfig: monotone needs one of -1, 0, +1 per input ({len(n_mfs)}), got {mono!r}")
        if any(mono) and (self.order != 0 or self.rules is not None):
            raise ValueError("FNNConfig: monotone needs order 0 (Sugeno) and the full rule grid (rules=None); "
                             f"got order={self.order}, {'explicit' if self.rules is not None else 'grid'} rules")
        for i, s in enumerate(mono):
            c = self.initial_centres()[i]
            if s and any(b <= a for a, b in itertools.pairwise(c)):
                raise ValueError(f"FNNConfig: monotone input {i} needs strictly increasing centres, got {c}")
        object.__setattr__(self, "monotone", mono)

    def _check_rules(self, n_mfs: tuple[int, ...]) -> None:
        rules = tuple(tuple(r) for r in self.rules)
        if not rules:
            raise ValueError("FNNConfig: rules is empty; pass None for the full grid")
        seen: dict[tuple[int, ...], int] = {}
        for k, rule in enumerate(rules):
            if len(rule) != len(n_mfs):
                raise ValueError(f"FNNConfig: rule {k} {rule} has {len(rule)} entries, expected {len(n_mfs)}")
            for i, j in enumerate(rule):
                if not _is_int(j):
                    raise ValueError(f"FNNConfig: rule {k} has a non-integer MF index {j!r} for input {i}")
                if not -1 <= j < n_mfs[i]:
                    raise ValueError(
                        f"FNNConfig: rule {k} has MF index {j} for input {i} which has only {n_mfs[i]} MFs "
                        "(use -1 for don't care)"
                    )
            if rule in seen:
                raise ValueError(f"FNNConfig: duplicate rule {rule} (rules {seen[rule]} and {k})")
            seen[rule] = k
        object.__setattr__(self, "rules", rules)

    def _check_per_mf(self, name: str) -> None:
        values = tuple(tuple(float(v) for v in per_input) for per_input in getattr(self, name))
        if len(values) != len(self.n_mfs):
            raise ValueError(f"FNNConfig: {name} has {len(values)} entries but there are {len(self.n_mfs)} inputs")
        for i, (vals, m) in enumerate(zip(values, self.n_mfs, strict=True)):
            if len(vals) != m:
                raise ValueError(f"FNNConfig: {name}[{i}] has {len(vals)} values but n_mfs[{i}] = {m}")
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"FNNConfig: {name}[{i}] must be finite, got {vals}")
        object.__setattr__(self, name, values)
        if name == "sigmas":
            for i, vals in enumerate(values):
                floor = self.sigma_floor_frac * (self.ranges[i][1] - self.ranges[i][0])
                if min(vals) <= floor:
                    raise ValueError(f"FNNConfig: sigmas[{i}] must all be > the sigma floor {floor:g}, got {vals}")
        else:
            self.initial_sigmas()  # the default widths must clear the floor too

    def initial_centres(self) -> tuple[tuple[float, ...], ...]:
        """c per input: the given centres, or evenly spaced over the range (one MF: the range centre)."""
        if self.centres is not None:
            return self.centres
        out = []
        for m, (lo, hi) in zip(self.n_mfs, self.ranges, strict=True):
            out.append(((lo + hi) / 2,) if m == 1 else tuple(lo + (hi - lo) * j / (m - 1) for j in range(m)))
        return tuple(out)

    def initial_sigmas(self) -> tuple[tuple[float, ...], ...]:
        """sigma per input: the given widths, or such that evenly spaced neighbours cross at mu = 0.5."""
        if self.sigmas is not None:
            return self.sigmas
        out = []
        for i, (m, (lo, hi)) in enumerate(zip(self.n_mfs, self.ranges, strict=True)):
            s = hi - lo if m == 1 else gaussian_crossing_sigma((hi - lo) / (m - 1))
            if s <= self.sigma_floor_frac * (hi - lo):
                raise ValueError(
                    f"FNNConfig: n_mfs[{i}] = {m} gives an initial sigma {s:g} below the sigma floor; "
                    "lower sigma_floor_frac or pass sigmas"
                )
            out.append((s,) * m)
        return tuple(out)

    def rule_list(self) -> tuple[tuple[int, ...], ...]:
        """The rule base: the explicit rules, or the full grid with the last input varying fastest."""
        if self.rules is not None:
            return self.rules
        return tuple(itertools.product(*(range(m) for m in self.n_mfs)))


class FuzzyNeuralNetwork(nn.Module):
    """Five-layer fuzzy neural network y = sum_r f_r(x) y_r(x) with normalised firing f (eq. 8, layers 1-5).

    Build with ``FuzzyNeuralNetwork(FNNConfig(...))`` or ``FuzzyNeuralNetwork(n_mfs=..., ranges=..., ...)``.

    Parameters (state-dict names): ``membership.c`` (n_in, M), ``membership.sigma_raw`` (n_in, M),
    ``consequent.w`` (R, n_out) or (R, n_in + 1, n_out); M = max(n_mfs), slots j >= n_mfs[i] are padding.
    Buffers: ``membership.sigma_floor`` (n_in, 1), ``membership.x_min`` / ``x_max`` (n_in,),
    ``membership.mask`` (n_in, M), ``rules.incidence`` (n_in * M, R), ``rules.table`` (R, n_in) long.
    """

    def __init__(self, config: FNNConfig | None = None, **kwargs) -> None:
        super().__init__()
        if config is None:
            config = FNNConfig(**kwargs)
        elif kwargs:
            raise TypeError(f"FuzzyNeuralNetwork: pass either a config or keyword arguments, not both: {kwargs}")
        self.config = config
        self.membership = GaussianMembership(config)
        self.rules = FuzzyRules(config)
        self.consequent = Consequent(config, self.rules.n_rules)

    # --- paper names ------------------------------------------------------------------------------------
    @property
    def c(self) -> nn.Parameter:
        """Centres c (n_in, M)."""
        return self.membership.c

    @property
    def sigma(self) -> torch.Tensor:
        """Widths sigma = floor + softplus(sigma_raw) (n_in, M)."""
        return self.membership.sigma

    @property
    def w(self) -> nn.Parameter:
        """Consequent weights w: (R, n_out) for order 0, (R, n_in + 1, n_out) for order 1 (last row: bias)."""
        return self.consequent.w

    @property
    def n_in(self) -> int:
        return len(self.config.n_mfs)

    @property
    def n_out(self) -> int:
        return self.config.n_out

    @property
    def n_rules(self) -> int:
        return self.rules.n_rules

    @property
    def rule_table(self) -> torch.Tensor:
        """(R, n_in) long: MF index per input for each rule, -1 for don't care."""
        return self.rules.table

    def param_groups(self) -> dict[str, list[nn.Parameter]]:
        """Parameters by the learning rate that drives them: eta_w (eq. 10), eta_c (eq. 11), eta_sigma (eq. 12)."""
        return {"w": [self.consequent.w], "c": [self.membership.c], "sigma": [self.membership.sigma_raw]}

    # --- the monotone constraint (config.monotone) ---------------------------------------------------------
    @torch.no_grad()
    def monotone_violation(self) -> float:
        """How far the parameters are from guaranteeing ``config.monotone`` (0.0: guaranteed).

        The guarantee: with product firing over the full grid, the normalised firing strengths factor into
        one distribution over MFs per input, and the output is the mean of w under them. It is monotone in
        input i if w is monotone along i's MF axis and the MFs of i have a monotone likelihood ratio on the
        input's range: d/dx log(mu_{j+1} / mu_j) = 2 (x - c_j) / sigma_j^2 - 2 (x - c_{j+1}) / sigma_{j+1}^2 >= 0,
        a line in x, so checked at both ends of the range. Returns the largest shortfall of either kind.
        """
        worst = 0.0
        for i, s in enumerate(self.config.monotone or ()):
            if s:
                worst = max(worst, float(self._mlr_shortfall(i).max()))
                w = self._w_grid().movedim(i, 0) * s
                worst = max(worst, float((w[:-1] - w[1:]).clamp(min=0).max()) if len(w) > 1 else 0.0)
        return worst

    def _w_grid(self) -> torch.Tensor:
        return self.consequent.w.reshape(*self.config.n_mfs, self.n_out)

    def _mlr_shortfall(self, i: int) -> torch.Tensor:
        """(2, m - 1): how much each adjacent MF pair of input i misses the likelihood-ratio order at lo, hi.

        The order is the same for either sign: higher MFs become likelier as x grows, and w's direction
        along the axis carries the sign.
        """
        m = self.config.n_mfs[i]
        c, sig = self.membership.c[i, :m], self.membership.sigma[i, :m]
        ends = torch.tensor(self.config.ranges[i], dtype=c.dtype, device=c.device)[:, None]  # (2, 1)
        slope = (ends - c) / sig**2  # (2, m): the derivative of log mu_j is -2 slope
        return (slope[:, 1:] - slope[:, :-1]).clamp(min=0)

    @torch.no_grad()
    def project_(self, previous: dict[str, torch.Tensor] | None = None) -> None:
        """Make the parameters satisfy ``config.monotone`` again (after an optimiser step or a w solve).

        w is projected onto the monotone grids (least squares, ``models.monotone.project``), then replaced by
        the largest monotone grid below it, exact where the iterative projection leaves a residual; the MFs
        of an input whose step broke the likelihood-ratio order are put back to ``previous`` ({"c",
        "sigma_raw"} before the step).
        """
        mono = self.config.monotone
        if not mono or not any(mono):
            return
        grid = self._w_grid().detach().cpu().double().numpy()
        if not np.array_equal(monotone.minorant(grid, mono), grid):  # w moved (not hybrid): back onto the cone
            self.set_monotone_w_(monotone.project(grid, mono, sweeps=10))
        for i, s in enumerate(mono):
            if s and previous is not None and bool(self._mlr_shortfall(i).max() > 0):
                self.membership.c[i].copy_(previous["c"][i])
                self.membership.sigma_raw[i].copy_(previous["sigma_raw"][i])

    @torch.no_grad()
    def set_monotone_w_(self, grid) -> None:
        """w <- the largest monotone grid below ``grid`` (a (n_mfs..., n_out) array): exactly feasible."""
        w = torch.as_tensor(monotone.minorant(grid, self.config.monotone), dtype=self.consequent.w.dtype)
        self.consequent.w.copy_(w.reshape(self.consequent.w.shape))

    # --- forward ----------------------------------------------------------------------------------------
    def memberships(self, x: torch.Tensor) -> torch.Tensor:
        """Membership grades mu (N, n_in, M) for x (N, n_in), eq. (8); padded slots are 0."""
        return torch.exp(self.membership(self.membership.clamp(x))) * self.membership.mask

    def firing(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised firing strengths (N, R) for x (N, n_in); each row sums to 1."""
        return self.rules(self.membership(self.membership.clamp(x)))

    def design_matrix(self, x: torch.Tensor) -> torch.Tensor:
        """(N, P) matrix A with forward(x) = A @ w.reshape(P, n_out); what hybrid learning solves for."""
        x = self.membership.clamp(x)
        return self.consequent.design(self.rules(self.membership(x)), x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Output (N, n_out) for inputs x (N, n_in); NaN inputs give NaN outputs."""
        x = self.membership.clamp(x)  # (N, n_in)
        log_mu = self.membership(x)  # (N, n_in, M)
        firing = self.rules(log_mu)  # (N, R)
        return self.consequent(firing, x)  # (N, n_out)

    def extra_repr(self) -> str:
        shown = ", ".join(f"{f.name}={getattr(self.config, f.name)}" for f in fields(self.config)
                          if f.name in ("n_mfs", "order", "n_out"))
        return f"{shown}, n_rules={self.n_rules}"
