"""The compact graph's math (``export.graph``) in numpy, for one parameter set or a population of them.

The benchmark's reference for onnxruntime, and the controller that closed-loop training flies: a batch
of vehicles where vehicle n uses parameter set ``member[n]``, so a whole population of candidate
controllers flies as one batched simulator run. The input rules are the contract's (``fnn_torch.contract``);
layers 2-5 are those of the exported graph, with each unit's centre c and width sigma per member, each
network normalised by a softmax over its own rules (the graph's firing floor, ``LOG_FIRING_FLOOR``, is
far below every network's strongest rule, so the two agree to float rounding).
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np

from fnn_torch import contract


class NumpyGraph:
    """command (N, 3) from sonar (N, 5), target_angle (N, 2), speed (N, 1) [, altitude (N, 1)], as the ONNX
    file computes it.

    Structure (shared): ``select`` (K,) feature column of each membership unit in X = [u, T] (N, 7),
    ``neg_incidence`` per network (K_k, R_k), output limits ``lo``, ``hi`` (3,). Parameters (per member P):
    ``c`` (P, K), ``sigma`` (P, K), ``w`` per network (P, R_k).
    """

    def __init__(self, compact, dtype=np.float64) -> None:
        self.dtype = dtype  # float32 computes as the ONNX file does; float64 for training
        def arr(t):
            return t.detach().cpu().numpy().astype(np.float64)

        self.select = np.asarray(compact.select, dtype=np.intp)
        self.units = list(compact.units)
        self.neg_incidence = [-arr(inc).astype(dtype) for inc in compact.incidence]
        self.lo, self.hi, self.lift = (arr(getattr(compact, k)).astype(dtype) for k in ("lo", "hi", "lift"))
        self.min_altitude_m = compact.min_altitude_m
        self.stop = compact.stop
        self.limits = (compact.range_m, compact.v_min, compact.v_max, compact.heading_rate_dps, compact.length_m)
        # psi(z) = -log mu of the units (``models.mf``): z^2 where every unit is Gaussian
        families = [compact.families[k] for k, n in enumerate(compact.units) for _ in range(n)]
        self.penalty = _Penalty(families, compact.unit_shape, dtype)
        inv_sigma = arr(compact.unit_scale)  # the scale of each unit: 1 / sigma
        self.set_params(arr(compact.unit_centre)[None] / inv_sigma, 1.0 / inv_sigma[None],
                        [arr(w)[None] for w in compact.consequents])  # the compact graph's own, as member 0
        self.member = None  # (N,) parameter set of each vehicle; None: set 0 for every vehicle
        self.grids = [_grid(self.select[lo:hi], -inc) for lo, hi, inc in zip(
            np.cumsum([0, *self.units[:-1]]), np.cumsum(self.units), self.neg_incidence, strict=True)]
        # the mirror images (the networks' parameters at mirrored inputs) and the expert's tie-breaks (fixed
        # parameters), ``CompactController._mirror_blocks``; each network's own output weighs ``coef``
        self.coef = np.asarray(compact.coef, dtype=dtype)
        images = [b for b in compact.extra if b["gather"] is not None]
        self.images = [(b["network"], dtype(b["coef"])) for b in images]  # each fires as its network's grid
        self.image_select = np.array([c for b in images for c in b["select"]], dtype=np.intp)
        self.image_sign = np.array([s for b in images for s in b["sign"]], dtype=dtype)
        self.image_gather = np.array([u for b in images for u in b["gather"]], dtype=np.intp)
        self.image_units = [len(b["select"]) for b in images]
        fixed = [(b["network"], dtype(b["coef"]), np.asarray(b["select"], dtype=np.intp),
                  (arr(b["centre"]) / arr(b["scale"])).astype(dtype), arr(b["scale"]).astype(dtype),
                  arr(b["consequents"]).astype(dtype)[None], np.asarray(b["sign"]) == 0,
                  _Penalty([compact.families[b.get("rules", b["network"]) % 3]] * len(b["select"]), b["shape"], dtype))
                 for b in compact.extra if b["gather"] is None]
        self.residuals = [(*f[:6], f[7]) for f in fixed if f[0] < 3]
        # the expert rules of the cautious networks (``contract.caution``): output 3 + k on the features, 6 + k
        # in open water (the units of sign 0 read u = 2), and for the heading and the pitch their tie-breaks' part of
        # the evasion (``AUVController._tie_evasion``), coef +1 on the features and -1 in open water
        self.references = [self._open_water(f) if f[0] >= 6 and f[6].any() else f for f in fixed if f[0] >= 3]
        self.ramp = None if compact.ramp is None else arr(compact.ramp).astype(dtype)
        # open water (every beam a network reads at D, u = 2): a full-grid block is its closed form there
        # (``_open_means``), computed per member once per ``set_params``; the rows near an echo fly the grid
        self.beams = [np.unique(self.select[lo:hi][self.select[lo:hi] < 5])
                      for lo, hi in pairwise(np.cumsum([0, *self.units]))]
        self.residual_means = [None if self.grids[k] is None else
                               _open_means(penalty((2.0 - centre) * scale)[None], w, self.grids[k], select)
                               for k, _, select, centre, scale, w, penalty in self.residuals]
        self._set_open_means()

    def set_params(self, c, sigma, w) -> None:
        """Load a population: c, sigma (P, K) and w, a list of three (P, R_k) arrays. The only way to change them:
        each block's open-water closed form is computed from them here."""
        self.c = np.atleast_2d(np.asarray(c, dtype=self.dtype))
        self.inv_sigma = 1.0 / np.atleast_2d(np.asarray(sigma, dtype=self.dtype))
        self.w = [np.atleast_2d(np.asarray(wk, dtype=self.dtype)) for wk in w]
        p = len(self.c)
        if self.inv_sigma.shape != self.c.shape or any(len(wk) != p for wk in self.w):
            raise ValueError(f"NumpyGraph: c {self.c.shape}, sigma {self.inv_sigma.shape} and w "
                             f"{[wk.shape for wk in self.w]} need one row per member")
        if hasattr(self, "grids"):  # (the constructor's first call comes before the structure)
            self._set_open_means()

    def _set_open_means(self) -> None:
        """Each full-grid network's and mirror image's open-water means per member (``_open_means``)."""
        zz = self.penalty((2.0 - self.c) * self.inv_sigma)  # (P, K): every unit at u = 2 (the angles' unused)
        self.open_means = [None if grid is None else _open_means(zz[:, lo:hi], w, grid, self.select[lo:hi])
                           for (lo, hi), w, grid in zip(pairwise(np.cumsum([0, *self.units])), self.w, self.grids,
                                                        strict=True)]
        gather, lo = self.image_gather, 0
        zi = self.penalty((2.0 * self.image_sign - self.c[:, gather]) * self.inv_sigma[:, gather], gather)
        self.image_means = []
        for (k, _), n in zip(self.images, self.image_units, strict=True):
            self.image_means.append(None if self.grids[k] is None else
                                    _open_means(zi[:, lo:lo + n], self.w[k], self.grids[k],
                                                self.image_select[lo:lo + n]))
            lo += n

    reads_altitude = True  # the simulator passes the altimeter: the floor of contract 2

    def __call__(self, sonar, target_angle, speed, altitude=None) -> np.ndarray:
        u, a = contract.features(np.asarray(sonar, self.dtype), np.asarray(target_angle, self.dtype),
                                 np.asarray(speed, self.dtype), *self.limits)
        x = np.concatenate([u, a], axis=1)  # (N, 7)
        n = len(x)
        m = np.zeros(n, dtype=np.intp) if self.member is None else self.member
        c, inv_sigma = self.c[m], self.inv_sigma[m]
        z = (x[:, self.select] - c) * inv_sigma  # (N, K)
        command = np.zeros((n, 3), dtype=self.dtype)
        # per network, its blocks: (penalties psi(z) (N, K_k), w, member per row, coef, open-water means, output)
        parts = [[(zz, w, m, coef, means, command[:, k])] for k, (zz, w, coef, means) in enumerate(zip(
            np.split(self.penalty(z), np.cumsum(self.units)[:-1], axis=1), self.w, self.coef, self.open_means,
            strict=True))]
        if self.images:  # models.mirror: 1/|G| sum_g chi(g) f(g x) ...
            zi = (x[:, self.image_select] * self.image_sign - c[:, self.image_gather]) * inv_sigma[:, self.image_gather]
            for (k, coef), zz, means in zip(self.images, np.split(self.penalty(zi, self.image_gather),
                                                                  np.cumsum(self.image_units)[:-1], axis=1),
                                            self.image_means, strict=True):
                parts[k].append((zz, self.w[k], m, coef, means, command[:, k]))
        alone = np.zeros(n, dtype=np.intp)  # ... plus the expert's tie-breaks: one fixed parameter set
        for (k, coef, select, centre, scale, w, penalty), means in zip(self.residuals, self.residual_means,
                                                                      strict=True):
            parts[k].append((penalty((x[:, select] - centre) * scale), w, alone, coef, means, command[:, k]))
        near = [np.flatnonzero((x[:, beams] < 2.0).any(axis=1)) for beams in self.beams]  # per network
        references = None if self.ramp is None else self._references(x, near, parts)
        for k in range(3):
            self._fire(k, parts[k], near[k])
        if references is not None:
            command = contract.caution(command, *references, self.ramp)
        return contract.limit_command(command, self.lo, self.hi, self.lift, np.asarray(sonar, self.dtype),
                                      None if altitude is None else np.asarray(altitude, self.dtype),
                                      self.min_altitude_m, self.limits[0], self.stop)

    def _fire(self, k: int, parts, near) -> None:
        """Network k's blocks into their outputs, as one grid evaluation (``_output``) of every block's rows near
        an echo stacked; a full-grid block's open-water rows from its closed form (``_open_means``). A part is
        (psi(z) (N, K_k) or, with ``rows``, (len(rows), K_k), w (P_w, R_k), member per row, coef, means or
        None, output view (N,)[, rows])."""
        stack, offset, ws = [], 0, []
        for zz, w, member, coef, means, out, *rows in parts:
            if rows:  # a reference: its rows alone, none of them in open water
                stack.append((zz, member + offset, coef, out, rows[0]))
            elif means is None or len(near) == len(zz):  # every row through the grid
                stack.append((zz, member + offset, coef, out, slice(None)))
            else:
                out += coef * _open_water_output(zz, member, *means)
                if len(near):
                    out[near] = 0.0  # those rows through the grid
                    stack.append((zz[near], member[near] + offset, coef, out, near))
            ws.append(w)
            offset += len(w)
        stack = [p for p in stack if len(p[0])]
        if not stack:
            return
        fired = _output(np.concatenate([p[0] for p in stack]), self.neg_incidence[k], np.concatenate(ws),
                        self.grids[k], np.concatenate([p[1] for p in stack]))
        lo = 0
        for zz, _, coef, out, rows in stack:
            out[rows] += coef * fired[lo:lo + len(zz)]
            lo += len(zz)

    def _references(self, x, near, parts) -> tuple[np.ndarray, np.ndarray]:
        """The expert rules' commands (N, 3) on the features x (N, 7) and in open water (``contract.caution``);
        0 in the columns of networks that are not cautious (the law then moves nothing there). A vehicle whose
        every beam a network reads is at D is in that network's open water: both are its command there, e = 0, and
        neither is computed (0 and 0: the law moves nothing, exactly as it would). The blocks that fire on the
        features join their network's ``parts`` (filled when ``_fire`` runs)."""
        out = np.zeros((2, len(x), 3), dtype=self.dtype)
        for output, coef, select, centre, scale, w, open_water, penalty in self.references:
            k = (output - 3) % 3
            rows = near[k]
            if len(rows) == 0:
                continue
            xr = x[rows]
            if open_water is None:  # the open-water command of a full grid: w holds its target-angle labels' means
                zz = penalty((xr[:, select] - centre) * scale)
                out[1, rows, k] += coef * _open_water_output(zz, None, w[None],  # one member: none to pick
                                                             np.arange(len(select)) if len(select) else None)
                continue
            xs = np.where(open_water, 2.0, xr[:, select])
            parts[k].append((penalty((xs - centre) * scale), w, np.zeros(len(rows), dtype=np.intp), coef, None,
                             out[(output - 3) // 3, :, k], rows))
        return out[0], out[1]

    def _open_water(self, block):
        """An open-water reference block of a full-grid network in closed form: every range unit sits at u = 2,
        so its labels' normalised memberships are constants, and the network is sum_l mu_l(T) Wbar_l / sum_l
        mu_l(T) over its target angle's labels l (Wbar_l: the mean consequent of label l's rules, weighed by
        those constants), or the constant Wbar for a network without an angle input. Other rule bases keep
        the block as it is."""
        output, coef, select, centre, scale, w, _, penalty = block
        k = (output - 3) % 3
        if self.grids[k] is None:
            return block
        wbar, angle = _open_means(penalty((2.0 - centre) * scale)[None], w, self.grids[k], select)
        angle = np.zeros(0, dtype=np.intp) if angle is None else angle
        return (output, coef, select[angle], centre[angle], scale[angle], wbar[0], None, penalty.part(angle))


class _Penalty:
    """psi(z) = -log mu (``models.mf``) of a list of units, each of its family and with its shape constants; z (N, K)
    holds the units in order (or the units ``idx``)."""

    def __init__(self, families, shapes, dtype) -> None:
        self.families, self.dtype = list(families), dtype
        self.shapes = [np.asarray(s, dtype=dtype) for s in shapes]
        self.gaussian = all(f.name == "gaussian" for f in self.families)

    def __eq__(self, other) -> bool:  # the same families and shape constants, unit by unit (``flights``' batching)
        return isinstance(other, _Penalty) and [f.name for f in self.families] == [f.name for f in other.families] \
            and len(self.shapes) == len(other.shapes) and all(np.array_equal(a, b) for a, b in
                                                              zip(self.shapes, other.shapes, strict=True))

    __hash__ = None

    def part(self, idx) -> _Penalty:
        """The penalty of the units ``idx`` alone."""
        return _Penalty([self.families[i] for i in idx], [self.shapes[i] for i in idx], self.dtype)

    def __call__(self, z, idx=None) -> np.ndarray:
        if self.gaussian:
            return z * z
        idx = np.arange(z.shape[-1]) if idx is None else np.asarray(idx)
        out = np.empty_like(z)
        names = [self.families[i].name for i in idx]
        for name in dict.fromkeys(names):
            cols = np.flatnonzero(np.asarray(names) == name)
            family = self.families[idx[cols[0]]]
            shape = np.stack([self.shapes[i] for i in idx[cols]], axis=0).reshape(len(cols), -1)  # (n, S)
            out[..., cols] = family.penalty_numpy(z[..., cols], *shape.T)
        return out


def _open_means(zz, w, grid, columns):
    """A full-grid block in open water, in closed form: every distance input at u = 2, so its labels' normalised
    memberships are constants per member, and the output is sum_l p_l(T) Wbar_l over the target angle's labels
    (p_l(T) its normalised memberships), Wbar_l the mean of label l's consequents under those constants.

    ``zz`` (P, K_k) the units' penalties at u = 2 (the angle units' are not read), ``w`` (P, R_k), ``columns``
    (K_k,) each unit's feature column (< 5: a distance). Returns (Wbar (P, L), the angle's units or None); L = 1
    and None for a block without an angle input."""
    slots, order = grid
    wk = w[:, order].reshape(len(w), *[len(s) for s in slots])  # one axis per input
    angle = None
    for axis in reversed(range(len(slots))):
        s = slots[axis]
        if columns[s[0]] >= 5:  # the target angle's labels stay
            angle = s
            continue
        mu = np.exp(zz[:, s].min(axis=1, keepdims=True) - zz[:, s])
        p = mu / mu.sum(axis=1, keepdims=True)
        wk = (wk * p.reshape(len(p), *[1] * axis, len(s), *[1] * (wk.ndim - 2 - axis))).sum(axis=axis + 1)
    return wk.reshape(len(w), -1), angle


def _open_water_output(zz, member, wbar, angle) -> np.ndarray:
    """A full-grid block's output (N,) on rows in open water, from its closed form (``_open_means``); ``member``
    (N,) picks each row's Wbar, and is not read when Wbar has one member."""
    m = member if len(wbar) > 1 else np.zeros(len(zz), dtype=np.intp)
    if angle is None:
        return wbar[m, 0]
    mu = np.exp(zz[:, angle].min(axis=1, keepdims=True) - zz[:, angle])
    return np.einsum("nl,nl->n", mu, wbar[m]) / mu.sum(axis=1)


def _output(zz, inc, w, grid, member) -> np.ndarray:
    """One network's output (N,) from its units' penalties psi(z) (N, K_k) (z^2 for Gaussians): vehicle n weighs
    its rules by w[member[n]], each row summed alike whatever flies beside it (a model scores the same alone and
    as one member of a population)."""
    if grid is None:
        f = zz @ inc  # (N, R_k) log firing
        e = np.exp(f - f.max(axis=1, keepdims=True))
        return np.einsum("nr,nr->n", e, w[member]) / e.sum(axis=1)
    # every combination of one label per input is a rule: the firing is the product of each input's
    # memberships, each input shifted by its largest (the same normalisation as the max over rules)
    slots, order = grid
    mus = [np.exp(zz[:, s].min(axis=1, keepdims=True) - zz[:, s]) for s in slots]
    e, den = mus[0], mus[0].sum(axis=1)
    for mu in mus[1:]:
        e = (e[:, :, None] * mu[:, None, :]).reshape(len(e), e.shape[1] * mu.shape[1])
        den = den * mu.sum(axis=1)
    return (e * w[:, order][member]).sum(axis=1) / den


def _grid(columns, incidence):
    """For a network whose rules are every combination of one membership unit per input: the units of each input
    (in the order of its first unit) and the rule of each combination in C order; None for any other rule base."""
    columns, incidence = np.asarray(columns), np.asarray(incidence)
    inputs = list(dict.fromkeys(columns.tolist()))
    slots = [np.flatnonzero(columns == col) for col in inputs]
    if not np.isin(incidence, (0.0, 1.0)).all() or (incidence.sum(axis=0) != len(inputs)).any():
        return None
    label = np.stack([np.argmax(incidence[s], axis=0) for s in slots])  # (inputs, R) the label of each rule
    if any((incidence[s].sum(axis=0) != 1).any() for s in slots):
        return None
    dims = [len(s) for s in slots]
    flat = np.ravel_multi_index(tuple(label), dims)
    if incidence.shape[1] != int(np.prod(dims)) or len(np.unique(flat)) != len(flat):
        return None
    order = np.empty(len(flat), dtype=np.intp)
    order[flat] = np.arange(len(flat))  # the rule of each grid cell
    return slots, order
