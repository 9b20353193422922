"""A compact inference graph of the three zero-order networks: the contract's math in few ONNX nodes.

The training modules keep sigma behind a softplus, inputs behind a clamp, and each network's features
gathered column by column; at inference all of that is constant. onnxruntime spends about a microsecond
per node on one vehicle, so the graph is arranged to have few nodes (29 with the stop envelope):

    k = ceil((T - 180) / 360)     (N, 2)    the turns to take off each target angle (NaN or inf if not finite)
    x = [d, T, V, k], cleaned     (N, 10)   one Concat; one Where puts the contract's value for NaN and -inf,
                                            one Min and one Max clamp ranges to [0, D] and V to its range
    y = x @ M + b                 (N, 26)   one Gemm: 13 numerators and their denominators (N, 36 with the
                                            stop envelope: per beam 2^100 (d - reach), above 0 where the
                                            echo lies off the path, and g = 2 a (d cos theta - d0) + (a dt)^2)
    q = clip(num / den, -1, 1)    (N, 13)   [d / S_c, (d - D) / (D - S_c), (T - 360 k) / 180, 1]; the clip
                                            makes the two pieces of eq. 7's distance feature, u - 1 =
                                            min(d / S_c, 1) + max((d - D) / (D - S_c), -1) (a Less and a Where
                                            fewer), and keeps the wrapped angle within +-180 deg (its last ulp)
    z = q @ P                     (N, K)    (u - c) / sigma of every membership unit of the three networks
                                            (``p`` is P on the contract's [u - 1, T, 1], ``readout`` the map
                                            from q to those, ``p_graph`` = readout @ p the graph's)
    firing = exp(psi(z) @ -A)     (N, R)    every rule of the three networks side by side (layers 2-3); psi the
                                            units' family's -log mu (``models.mf``), z^2 for the Gaussian
    [num, den] = firing @ W       (N, 6)    the consequents and the firing sums of each network (layers 4-5)
    with ``net.mirror``           (N, 3)    the blocks of rules are B > 3 (each network, its mirror images,
                                            which read swapped beams and a negated angle with the network's
                                            own parameters, and the expert's tie-breaks, ``models.mirror``):
                                            z, the firing and [num, den] are computed block by block, (B, N, .)
                                            with batched MatMuls (a sixth of the dense incidence's work), and a
                                            Mul and a ReduceSum weigh the blocks' outputs into the command
    with ``net.caution``          (N, 9)    the expert rules fire as blocks too, on the readings and in open
                                            water (their range units at u = 2), and the command is made no less
                                            evasive than theirs (``contract.caution``) before its limits
    ceiling = [H_max, P_max, r - a dt]  (N, 3)  the stop envelope: the nearest echo in the path is the
                                            least max(g, 2^100 (d - reach)) of the beams (a beam off the path
                                            reads far above any g: one Max, no comparison and no Where); one
                                            Gemm of its root r = sqrt(g), r kept within [a dt, V_max + a dt]
    command = num / den, within its floor and ceiling

No Softmax and no padding: a network's rules are normalised by their own firing sum. A firing strength is
floored at ``exp(LOG_FIRING_FLOOR)``: onnxruntime's Exp and MatMul take several times longer on numbers
below float32's normal range, and a network whose every rule fires below the floor still divides by a
positive sum. Wherever one rule of a network fires above exp(-60) (``tests/test_contract.py`` holds the
expert to it), the floor moves no output by more than float32 rounding.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from fnn_torch import contract
from fnn_torch.models.auv import ANGLE_INDEX, NETWORKS, SONAR_INDEX, AUVController

#: the smallest log firing strength the graph computes with: exp(-80) = 1.8e-35, far enough above float32's
#: smallest normal number (1.2e-38) that its products with consequents above 1e-3 in size stay normal too
LOG_FIRING_FLOOR = -80.0
#: the clamp of the wrap turns k: +inf clamps to (360 MAX_TURNS, MAX_TURNS), which wraps to exactly 0, and
#: every finite angle up to 360 MAX_TURNS = 2.4e38 degrees (float32's largest is 3.4e38) wraps, exactly up to
#: about 1.3e8 degrees (where 360 k stops being exact in float32) and within a few ulps of the angle beyond
MAX_TURNS = float(2**119)
#: the quotients num / den of the Gemm's output: two per range, one per target angle, and the constant 1
QUOTIENTS = 13
#: the stop envelope's scale of how far an echo lies beyond the path, 2^100 (d - reach): exact in float32, and
#: above every g in the graph (g <= (V_max + a dt)^2) for any d one float32 step beyond a reach of 1e-18 m or more
#: (``stop_width_m=0`` makes S1's and S2's reach 0, ``stop_height_m=0`` S4's and S5's: a range below 2^-100 g,
#: under 1e-28 m, counts as 0 m does)
BEYOND_SCALE = 2.0 ** 100
#: the value of a beam that never counts (every echo of S1, S2, S4, S5 with ``stop_beams=forward``), and the
#: negative of the one that always does (S3): far above any g and any 2^100 (d - reach) with d <= D
FAR = 2.0 ** 120


def _column(inp: str) -> int:
    """The column of input ``inp`` in the contract's cleaned features [d (5), T (2), ...]."""
    return SONAR_INDEX[inp] if inp in SONAR_INDEX else 5 + ANGLE_INDEX[inp]


def _root_bounds(v_max: float, a_dt: float) -> tuple[float, float]:
    """(g_min, g_max): the float32 bounds of g whose roots r = sqrt(g) give a stop speed r - a_dt within
    [0, v_max] in float32 (as onnxruntime computes it), as close to the exact bounds as float32 allows, so
    that the envelope's speed is never a rounding below 0 or above the speed limit."""
    f32, step, top = np.float32, np.float32(a_dt), np.float32(v_max)

    def speed(g):
        return np.sqrt(g) - step

    lo, hi = f32(a_dt ** 2), f32((v_max + a_dt) ** 2)
    for _ in range(8):  # a few ulps towards the exact bound, while the speed stays within the limit
        if speed(np.nextafter(lo, f32(0.0))) >= 0.0:
            lo = np.nextafter(lo, f32(0.0))
        if speed(np.nextafter(hi, f32(np.inf))) <= top:
            hi = np.nextafter(hi, f32(np.inf))
    while speed(lo) < 0.0:
        lo = np.nextafter(lo, f32(np.inf))
    while speed(hi) > top:
        hi = np.nextafter(hi, f32(0.0))
    return float(lo), float(hi)


def _fixed_units(net, units) -> dict:
    """A fixed block's units (``CompactController._mirror_blocks``): ``scale`` (1 / sigma), ``centre`` (c / sigma) and
    ``shape`` of each (input position, mf index) in ``units`` of the network ``net``, and its ``consequents``."""
    with torch.no_grad():
        scale, c = 1.0 / net.sigma.detach().double(), net.c.detach().double()
        shape = net.membership.shape.detach().double()
    return {"scale": torch.tensor([float(scale[i, j]) for i, j in units]),
            "centre": torch.tensor([float(c[i, j] * scale[i, j]) for i, j in units]),
            "shape": [[float(v) for v in shape[i, j]] for i, j in units],
            "consequents": net.w.detach()[:, 0].clone()}


class CompactController(nn.Module):
    """Inference-only twin of a zero-order ``AUVController`` (same inputs, same output).

    Besides the buffers of the graph, it keeps the networks' structure for the numpy reference
    (``export.reference``): ``select`` (the feature column of each of the K membership units of all three
    networks, in order), ``units`` (K_k per network), ``unit_scale`` (1 / sigma, float32), ``unit_centre``
    (c / sigma, float32), ``incidence`` [(K_k, R_k)] and ``consequents`` [(R_k,)].
    """

    def __init__(self, model: AUVController) -> None:
        super().__init__()
        v, s = model.vehicle, model.sonar
        self.range_m = float(s.range_m)
        self.v_min, self.v_max = float(v.min_speed_mps), float(v.max_speed_mps)
        self.heading_rate_dps, self.length_m = float(v.max_heading_rate_dps), float(v.length_m)
        contract.check_limit_below_range(self.v_max, self.heading_rate_dps, self.length_m, self.range_m,
                                         "CompactController")
        self.select, centre, inv_sigma, self.incidence, self.consequents = [], [], [], [], []
        self.families, self.unit_shape = [], []  # each network's MF family (``models.mf``); each unit's shape
        per_network = []  # the (input position, mf index) of each network's units
        for name, (inputs, _) in NETWORKS.items():
            net = model.nets[name]
            if net.config.order != 0:
                raise ValueError("CompactController handles zero-order networks; export the module itself")
            with torch.no_grad():
                sigma, shape = net.sigma.detach(), net.membership.shape.detach()
            self.families.append(net.membership.family)
            units = []  # (input position, mf index) of each membership unit of this network
            for i, inp in enumerate(inputs):
                for j in range(net.config.n_mfs[i]):
                    units.append((i, j))
                    self.select.append(_column(inp))
                    centre.append(float(net.c.detach()[i, j]))
                    inv_sigma.append(1.0 / float(sigma[i, j]))
                    self.unit_shape.append([float(v) for v in shape[i, j]])
            m = net.membership.c.shape[1]
            inc = net.rules.incidence  # (n_in * M, R), rows i * M + j
            self.incidence.append(torch.stack([inc[i * m + j] for i, j in units]))  # (K_k, R_k)
            self.consequents.append(net.w.detach()[:, 0].clone())  # (R_k,)
            per_network.append(units)
        self.units = [b.shape[0] for b in self.incidence]  # membership units per network (16, 16, 15)
        self.unit_scale = torch.tensor(inv_sigma)  # (K,) 1 / sigma
        self.unit_centre = torch.tensor(centre) * self.unit_scale  # (K,) c / sigma
        self._mirror_blocks(model, per_network)
        self.min_altitude_m = float(v.min_altitude_m)
        self.stop = v.stop(model.sonar)  # the stop envelope (contract.command_ceiling), or None
        self.register_buffer("lo", model.lo.clone())
        self.register_buffer("hi", model.hi.clone())
        self.register_buffer("lift", model.lift.clone())
        self._input_buffers()
        self._network_buffers()
        if self.ramp is not None:
            self.register_buffer("caution_ramp", self.ramp.clone())

    def _mirror_blocks(self, model: AUVController, per_network) -> None:
        """The networks' mirror images and the expert's tie-breaks (``models.mirror``) as ``extra`` blocks after
        the three networks, each a dict: ``network`` (whose output it adds to), ``coef``, ``select`` and ``sign``
        (each unit reads sign * feature[select]), and either ``gather`` (the image's units are these units of
        the network, its consequents the network's) or its own ``centre`` (c / sigma), ``scale`` (1 / sigma) and
        ``consequents`` (a residual network). ``coef`` holds each network's own weight, 1 / |G|."""
        self.extra, self.coef = [], []
        lo = 0
        for k, (name, (inputs, _)) in enumerate(NETWORKS.items()):
            group, units = model.images[name], per_network[k]
            base = list(range(lo, lo + len(units)))
            self.coef.append(1.0 / len(group))
            for g in group[1:]:  # unit (i, j) of the image reads input perm[i], negated where sign[i] is
                self.extra.append({"network": k, "coef": g.chi / len(group), "gather": base,
                                   "select": [_column(inputs[g.perm[i]]) for i, _ in units],
                                   "sign": [g.sign[i] for i, _ in units]})
            if name in model.residual:
                r = model.residual[name]
                self.extra.append({"network": k, "coef": 1.0, "gather": None,
                                   "select": [self.select[u] for u in base], "sign": [1.0] * len(base),
                                   **_fixed_units(r, units)})
            lo += len(units)
        self.ramp = None
        if model.reference:  # the expert rules of the cautious networks, and the same in open water
            self.ramp = model.caution_ramp()
            lo = 0
            for k, name in enumerate(NETWORKS):
                base, units = list(range(lo, lo + len(per_network[k]))), per_network[k]
                lo += len(units)
                if name not in model.reference:
                    continue
                rules = model.reference[name]
                blocks = [(rules, 3 + k, False, 1.0), (rules, 6 + k, True, 1.0)]
                if model.bounds_ties(name):  # AUVController._tie_evasion: + r(x) - r(x_open)
                    blocks += [(model.residual[name], 6 + k, False, 1.0), (model.residual[name], 6 + k, True, -1.0)]
                for net, output, open_water, coef in blocks:
                    # in open water a range unit reads no feature (sign 0) and sits at u = 2
                    sign = [0.0 if open_water and self.select[u] < 5 else 1.0 for u in base]
                    self.extra.append({"network": output, "rules": k, "coef": coef, "gather": None,
                                       "select": [self.select[u] for u in base], "sign": sign,
                                       **_fixed_units(net, units)})

    def blocks(self):
        """Every block of rules the graph fires, the three networks first: (select, sign, scale, centre,
        incidence, consequents, network, coef, family, shape), ``shape`` each unit's shape constants."""
        lo = 0
        for k, inc in enumerate(self.incidence):
            part = slice(lo, lo + inc.shape[0])
            yield (self.select[part], [1.0] * inc.shape[0], self.unit_scale[part], self.unit_centre[part], inc,
                   self.consequents[k], k, self.coef[k], self.families[k], self.unit_shape[part])
            lo += inc.shape[0]
        for b in self.extra:
            k, g = b["network"], b.get("gather")
            scale = self.unit_scale[g] if g is not None else b["scale"]
            centre = self.unit_centre[g] if g is not None else b["centre"]
            shape = [self.unit_shape[u] for u in g] if g is not None else b["shape"]
            rules = b.get("rules", k)
            yield (b["select"], b["sign"], scale, centre, self.incidence[rules],
                   self.consequents[rules] if g is not None else b["consequents"], k, b["coef"],
                   self.families[rules], shape)

    # ---- the buffers -------------------------------------------------------------------------------------

    def _input_buffers(self) -> None:
        """The cleaning of x, and the Gemm's matrix and offset: y = [num (13), den (13)] and with the stop
        envelope [2^100 (d - reach) (5), g (5)] too."""
        d_m, l_m = self.range_m, self.length_m
        per_mps = float(contract.limit_distance(1.0, self.heading_rate_dps, 0.0))  # S_c = per_mps V + l
        self.register_buffer("fill", torch.tensor([0.0] * 5 + [0.0] * 2 + [self.v_max] + [0.0] * 2))
        turns = 360.0 * MAX_TURNS  # an angle clamped here with its turns clamped to MAX_TURNS wraps to 0
        self.register_buffer("x_hi", torch.tensor([d_m] * 5 + [turns] * 2 + [self.v_max] + [MAX_TURNS] * 2))
        self.register_buffer("x_lo", torch.tensor([0.0] * 5 + [-turns] * 2 + [self.v_min] + [-MAX_TURNS] * 2))
        width = 2 * QUOTIENTS + (10 if self.stop is not None else 0)
        mix, offset = torch.zeros(10, width, dtype=torch.float64), torch.zeros(width, dtype=torch.float64)
        den = QUOTIENTS
        for i in range(5):  # d / S_c and (d - D) / (D - S_c)
            mix[i, i], mix[7, den + i], offset[den + i] = 1.0, per_mps, l_m
            mix[i, 5 + i], offset[5 + i] = 1.0, -d_m
            mix[7, den + 5 + i], offset[den + 5 + i] = -per_mps, d_m - l_m
        for j in (5, 6):  # the wrapped angle T - 360 k, over 180
            mix[j, 5 + j], mix[j + 3, 5 + j], offset[den + 5 + j] = 1.0, -360.0, 180.0
        offset[[12, den + 12]] = 1.0  # the constant column: 1 / 1, which carries the units' centres
        if self.stop is not None:
            accel, dt, margin, beams, side_deg, width_m, height_m = self.stop
            ahead, reach = contract.stop_beams(beams, side_deg, width_m, height_m)
            for i in range(5):  # beyond = 2^100 (d - reach) > 0 off the path; g = 2 a (d cos theta - d0) + (a dt)^2
                if math.isfinite(reach[i]):
                    mix[i, 2 * den + i], offset[2 * den + i] = BEYOND_SCALE, -BEYOND_SCALE * reach[i]
                else:  # S3 always counts (max(g, -FAR) = g); a beam that never counts reads FAR
                    offset[2 * den + i] = -FAR if reach[i] > 0 else FAR
                mix[i, 2 * den + 5 + i] = 2.0 * accel * ahead[i]
                offset[2 * den + 5 + i] = (accel * dt) ** 2 - 2.0 * accel * margin
            # sqrt(g) is kept within [a dt, V_max + a dt] (to float32): one Gemm forms the ceiling [H_max, P_max, V]
            self.g_min, self.g_max = _root_bounds(float(self.hi[2]), accel * dt)
            self.register_buffer("ceiling_of_root", torch.tensor([[0.0, 0.0, 1.0]]))
            self.register_buffer("ceiling_offset", torch.tensor([float(self.hi[0]), float(self.hi[1]), -accel * dt]))
        self.register_buffer("mix", mix.float())
        self.register_buffer("offset", offset.float())

    def _network_buffers(self) -> None:
        """P (8, K) on the contract's features f = [u - 1, T, 1]: each unit's sign / sigma at its feature and
        -(c - 1) / sigma or -c / sigma at the constant 1;
        -A (K, R): the rules' incidence; W (R, 2B): each block's consequents and ones; with mirror images, the same
        block by block (``_block_buffers``)."""
        blocks = list(self.blocks())
        n_blocks = len(blocks)
        k_all, r_all = sum(len(b[0]) for b in blocks), sum(b[4].shape[1] for b in blocks)
        p, neg_inc, w = torch.zeros(8, k_all), torch.zeros(k_all, r_all), torch.zeros(r_all, 2 * n_blocks)
        unit = rule = 0
        for b, (select, sign, scale, centre, inc, wk, *_) in enumerate(blocks):
            n_units, n_rules = inc.shape
            for s, (col, sg, g, cg) in enumerate(zip(select, sign, scale, centre, strict=True)):
                if sg < 0 and col < 5:
                    raise ValueError("CompactController: a mirror image negates angles, never a range")
                p[col, unit + s] = sg * g
                # f holds u - 1 for a range: z = (u - c) / sigma = (u - 1) / sigma - (c - 1) / sigma; a range unit
                # of sign 0 reads no feature and sits at u = 2 (open water): z = (2 - c) / sigma
                p[7, unit + s] = -(cg - (g if col < 5 else 0.0)) + (g if col < 5 and sg == 0 else 0.0)
            neg_inc[unit:unit + n_units, rule:rule + n_rules] = -inc  # the sign makes log mu = -psi(z)
            w[rule:rule + n_rules, b], w[rule:rule + n_rules, n_blocks + b] = wk, 1.0
            unit, rule = unit + n_units, rule + n_rules
        self.n_blocks = n_blocks
        self.register_buffer("p", p)
        readout = torch.zeros(QUOTIENTS, 8)  # f = q @ readout: [u - 1, T, 1] from the clipped quotients
        for i in range(5):
            readout[i, i] = readout[5 + i, i] = 1.0
        readout[10, 5] = readout[11, 6] = 180.0
        readout[12, 7] = 1.0
        self.register_buffer("readout", readout)
        self.register_buffer("p_graph", readout @ p)  # (13, K): P on the quotients, as the graph computes z
        self.register_buffer("neg_incidence", neg_inc)
        self.register_buffer("w", w)
        # every unit Gaussian: the firing floor holds (one rule fires above exp(-60)); other families (bounded
        # supports, exponential tails) can leave a network's every rule below it, so each block is normalised by
        # its own strongest rule first, as the torch module's softmax and the numpy twin do (``_block_buffers``)
        self.shifted = any(b[8].name != "gaussian" for b in blocks)
        self.blocked = bool(self.extra) or self.shifted
        if self.blocked:
            self._block_buffers(blocks)
        self._penalty_buffers(blocks)

    def _block_buffers(self, blocks) -> None:
        """With mirror blocks, the firing block by block: P (B, 13, K_max) gives each block's z (B, N, K_max), -A
        (B, K_max, R_max) its log firing, W (B, R_max, 2) its consequents and ones, and the mix (B, 1, 3) weighs the
        blocks' outputs into the command. Eight small MatMuls side by side do a sixth of the dense one's work; a
        padded unit reads 0 and no rule uses it, a padded rule fires exp(0) = 1 and weighs 0 in both sums."""
        k_max, r_max = max(len(b[0]) for b in blocks), max(b[4].shape[1] for b in blocks)
        p3, inc3 = torch.zeros(len(blocks), QUOTIENTS, k_max), torch.zeros(len(blocks), k_max, r_max)
        outputs = 9 if self.ramp is not None else 3  # the command, and with caution the rules' in and out of open water
        w3, mix3 = torch.zeros(len(blocks), r_max, 2), torch.zeros(len(blocks), 1, outputs)
        unit = 0
        for b, (_, _, _, _, inc, wk, network, coef, *_) in enumerate(blocks):
            n_units, n_rules = inc.shape
            p3[b, :, :n_units] = self.p_graph[:, unit:unit + n_units]
            inc3[b, :n_units, :n_rules] = -inc
            w3[b, :n_rules, 0], w3[b, :n_rules, 1] = wk, 1.0
            mix3[b, 0, network] = coef
            unit += n_units
        self.register_buffer("p_blocks", p3)
        self.register_buffer("neg_incidence_blocks", inc3)
        if self.shifted:  # a padded rule never is a block's strongest: its log firing sits far below every real one's
            bias = torch.zeros(len(blocks), 1, r_max)
            for b, block in enumerate(blocks):
                bias[b, 0, block[4].shape[1]:] = -1e4
            self.register_buffer("rule_bias_blocks", bias)
        self.register_buffer("w_blocks", w3)
        self.register_buffer("mix_blocks", mix3)

    def _penalty_buffers(self, blocks) -> None:
        """psi(z) of every unit, as its family computes it (``models.mf``): ``penalty_parts`` lists (family, mask,
        shape) per family present, with the mask (1 on its units) and its shape constants laid out as z is, (1, K)
        or with blocks (B, 1, K_max); a padded unit gets the family's default shape (its psi at z = 0 is finite and
        no rule reads it). Gaussian units alone need none of it: psi = z^2, as the graph always computed."""
        names = list(dict.fromkeys(b[8].name for b in blocks))
        self.penalty_parts = []
        if names == ["gaussian"]:
            return
        layout = (len(blocks), 1, max(len(b[0]) for b in blocks)) if self.blocked else \
            (1, sum(len(b[0]) for b in blocks))
        for f, name in enumerate(names):
            family = next(b[8] for b in blocks if b[8].name == name)
            mask = torch.zeros(layout)
            shape = torch.tensor(list(family.shape.values())).reshape(-1, *[1] * len(layout)).repeat(1, *layout)
            unit = 0
            for b, block in enumerate(blocks):
                n_units = len(block[0])
                at = (b, 0, slice(0, n_units)) if self.blocked else (0, slice(unit, unit + n_units))
                if block[8].name == name:
                    mask[at] = 1.0
                    if family.shape:
                        shape[(slice(None), *at)] = torch.tensor(block[9], dtype=torch.float32).T
                unit += n_units
            self.register_buffer(f"penalty_mask_{f}", mask)
            self.register_buffer(f"penalty_shape_{f}", shape)
            self.penalty_parts.append(family)

    def penalty(self, z: torch.Tensor) -> torch.Tensor:
        """psi(z) = -log mu of every unit (``_penalty_buffers``); z * z where every unit is Gaussian."""
        if not self.penalty_parts:
            return z * z
        out = None
        for f, family in enumerate(self.penalty_parts):
            mask, shape = getattr(self, f"penalty_mask_{f}"), getattr(self, f"penalty_shape_{f}")
            psi = family.penalty_torch(z, *shape.unbind(0))
            part = psi if len(self.penalty_parts) == 1 else psi * mask
            out = part if out is None else out + part
        return out

    # ---- the graph ---------------------------------------------------------------------------------------

    def features(self, sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor):
        """(q, beyond, g): the clipped quotients (N, 13), and with the stop envelope each beam's 2^100 (d - reach)
        of its clean range d and its g (N, 5) (else None, None). ``q @ readout`` is the contract's features
        [u - 1, T, 1]."""
        return self._features(sonar, target_angle, speed)[:3]

    def _features(self, sonar, target_angle, speed):
        """``features`` and (d, T): the clean ranges (N, 5) and the wrapped target angles (N, 2), numerators of
        the quotients, which the contract-3 stages read (``export.stages``)."""
        turns = torch.ceil((target_angle - 180.0) / 360.0)
        x = torch.cat([sonar, target_angle, speed, turns], dim=1)
        x = torch.where(x > -math.inf, x, self.fill)  # NaN and -inf
        x = torch.maximum(torch.minimum(x, self.x_hi), self.x_lo)  # +inf, and the clamps
        parts = torch.addmm(self.offset, x, self.mix).split([QUOTIENTS] * 2 + [5, 5] * (self.stop is not None), dim=1)
        q = torch.clamp(parts[0] / parts[1], -1.0, 1.0)
        envelope = tuple(parts[2:]) if self.stop is not None else (None, None)
        return q, *envelope, x[:, :5], parts[0][:, 10:12]

    def forward(self, sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor,
                altitude: torch.Tensor | None = None) -> torch.Tensor:
        return self.run(sonar, target_angle, speed, altitude)[0]

    def run(self, sonar, target_angle, speed, altitude=None):
        """(command, d, T, V_stop): the command, and for the stages the clean ranges (N, 5), the wrapped target
        angles (N, 2) and the stop envelope's speed (N, 1) (None without the envelope)."""
        q, beyond, g, d, angles = self._features(sonar, target_angle, speed)
        if self.blocked:  # the networks' mirror images and the expert's tie-breaks (``models.mirror``), block by block
            z = torch.matmul(q, self.p_blocks)  # (B, N, K_max)
            log_firing = torch.matmul(self.penalty(z), self.neg_incidence_blocks)  # (B, N, R_max)
            if self.shifted:  # each block by its strongest rule (``_network_buffers``)
                log_firing = log_firing + self.rule_bias_blocks
                log_firing = log_firing - log_firing.amax(dim=2, keepdim=True)
            firing = torch.exp(torch.clamp(log_firing, min=LOG_FIRING_FLOOR))
            num, den = torch.matmul(firing, self.w_blocks).split(1, dim=2)  # (B, N, 1) each
            command = (num / den * self.mix_blocks).sum(dim=0)  # (N, 3), with caution (N, 9)
            if self.ramp is not None:  # no less evasive than the expert rules (contract.caution)
                command = contract.caution(*command.split(3, dim=1), self.caution_ramp)
        else:
            z = q @ self.p_graph  # (N, K)
            firing = torch.exp(torch.clamp(self.penalty(z) @ self.neg_incidence, min=LOG_FIRING_FLOOR))  # (N, R)
            num, den = (firing @ self.w).split(self.n_blocks, dim=1)
            command = num / den
        floor = self.lo if altitude is None else contract.command_floor(self.lo, self.lift, altitude,
                                                                        self.min_altitude_m)
        ceiling, stop = self.hi, None
        if g is not None:  # sqrt(g) - a dt of the nearest echo in the path: the stop speed (contract.stop_speed)
            nearest = torch.maximum(g, beyond).amin(dim=1, keepdim=True)
            root = torch.sqrt(torch.clamp(nearest, self.g_min, self.g_max))
            ceiling = torch.addmm(self.ceiling_offset, root, self.ceiling_of_root)
            stop = ceiling[:, 2:]
        return torch.minimum(torch.maximum(command, floor), ceiling), d, angles, stop

