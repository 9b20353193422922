"""A compact inference graph of the three zero-order networks: the same math in few ONNX nodes.

The training modules keep sigma behind a softplus, inputs behind a clamp, and each network's features
gathered column by column; at inference all of that is constant. Here the inputs become X = [u - 1, T]
(N, 7) in the contract's graph arrangement (``contract.graph_features``), and the three networks run as
one stack: each is padded to the same K membership units and R rules, so that

    z = X @ P - c                (3, N, K)   P (3, 7, K) picks each unit's column and scales it by 1 / sigma
    log firing = z^2 @ -A        (3, N, R)   A (3, K, R): the rule incidence (layers 2-3, log mu = -z^2)
    command = softmax(.) @ w     (N, 3)      one Softmax for all three networks (layer 4), then layer 5

A padded rule never fires: it reads a padded unit whose z is 1e15, so its log firing is -1e30 and its
softmax weight exactly 0. No Gather anywhere. With the altimeter (contract 2) the command's lower bound
rises to P >= 0 below the altitude floor; with the stop envelope (``vehicle.stop_envelope``) V's upper
bound falls to ``contract.stop_speed`` of the nearest echo in the path (``contract.nearest_echo``).
"""

from __future__ import annotations

import torch
from torch import nn

from fnn_torch import contract
from fnn_torch.models.auv import ANGLE_INDEX, NETWORKS, SONAR_INDEX, AUVController

#: z of the padded unit that the padded rules read: z^2 = 1e30, far below any real log firing, finite
NEVER = 1e15


class CompactController(nn.Module):
    """Inference-only twin of a zero-order ``AUVController`` (same inputs, same output).

    Besides the stacked buffers of the graph, it keeps the networks' structure unpadded for the numpy
    reference (``export.reference``): ``select`` (the feature column of each of the K membership units of
    all three networks, in order), ``units`` (K_k per network), ``unit_scale`` (1 / sigma, float32),
    ``unit_centre`` (c / sigma, float32), ``incidence`` [(K_k, R_k)] and ``consequents`` [(R_k,)].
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
        for name, (inputs, _) in NETWORKS.items():
            net = model.nets[name]
            if net.config.order != 0:
                raise ValueError("CompactController handles zero-order networks; export the module itself")
            with torch.no_grad():
                sigma = net.sigma.detach()
            units = []  # (input position, mf index) of each membership unit of this network
            for i, inp in enumerate(inputs):
                col = SONAR_INDEX[inp] if inp in SONAR_INDEX else 5 + ANGLE_INDEX[inp]
                for j in range(net.config.n_mfs[i]):
                    units.append((i, j))
                    self.select.append(col)
                    centre.append(float(net.c.detach()[i, j]))
                    inv_sigma.append(1.0 / float(sigma[i, j]))
            m = net.membership.c.shape[1]
            inc = net.rules.incidence  # (n_in * M, R), rows i * M + j
            self.incidence.append(torch.stack([inc[i * m + j] for i, j in units]))  # (K_k, R_k)
            self.consequents.append(net.w.detach()[:, 0].clone())  # (R_k,)
        self.units = [b.shape[0] for b in self.incidence]  # membership units per network (16, 16, 15)
        self.unit_scale = torch.tensor(inv_sigma)  # (K,) 1 / sigma
        self.unit_centre = torch.tensor(centre) * self.unit_scale  # (K,) c / sigma
        self._stack()
        self.register_buffer("lo", model.lo.clone())
        self.register_buffer("hi", model.hi.clone())
        self.register_buffer("lift", model.lift.clone())
        self.min_altitude_m = float(v.min_altitude_m)
        self.stop = v.stop(model.sonar)  # the stop envelope (contract.command_ceiling), or None

    def _stack(self) -> None:
        """The graph's buffers: the three networks padded to K units (the most + 1 padded) and R rules."""
        k_pad = max(self.units) + 1
        r_pad = max(b.shape[1] for b in self.incidence)
        p, c = torch.zeros(3, 7, k_pad), torch.zeros(3, 1, k_pad)
        neg_inc, w = torch.zeros(3, k_pad, r_pad), torch.zeros(3, r_pad, 1)
        first = 0
        for k, (inc, wk) in enumerate(zip(self.incidence, self.consequents, strict=True)):
            n_units, n_rules = inc.shape
            for slot in range(n_units):
                col, g = self.select[first + slot], self.unit_scale[first + slot]
                p[k, col, slot] = g
                # X holds u - 1 for a range: z = (u - c) / sigma = (u - 1) / sigma - (c - 1) / sigma
                c[k, 0, slot] = self.unit_centre[first + slot] - (g if col < 5 else 0.0)
            first += n_units
            neg_inc[k, :n_units, :n_rules] = -inc  # the sign makes log mu = -z^2
            c[k, 0, -1] = -NEVER  # the padded unit: P's column is 0, so z = NEVER
            neg_inc[k, -1, n_rules:] = -1.0  # the padded rules read only the padded unit
            w[k, :n_rules, 0] = wk
        self.register_buffer("p", p)
        self.register_buffer("c", c)
        self.register_buffer("neg_incidence", neg_inc)
        self.register_buffer("w", w)

    def forward(self, sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor,
                altitude: torch.Tensor | None = None) -> torch.Tensor:
        x = contract.graph_features(sonar, target_angle, speed, self.range_m, self.v_min, self.v_max,
                                    self.heading_rate_dps, self.length_m)  # (N, 7)
        z = x @ self.p - self.c  # (3, N, K)
        firing = torch.softmax((z * z) @ self.neg_incidence, dim=-1)  # (3, N, R)
        out = (firing @ self.w).reshape(3, -1).T  # (N, 3); onnxruntime's Einsum and broadcast Mul are slower
        return contract.limit_command(out, self.lo, self.hi, self.lift, sonar, altitude, self.min_altitude_m,
                                      self.range_m, self.stop)
