"""The paper's three networks H(S1, S2, S3, T_H), P(S3, S4, S5, T_V), V(S1..S5) and the preprocessing feeding them.

Distances are fuzzified against the speed-dependent limit distance S_c(V) = R(V) + l (eq. 7) and the
sonar range D. Each range d is mapped, with the current speed V, onto one normalised axis

    u = d / S_c                          for d <  S_c   (label I: inside the limit distance, u in [0, 1))
    u = 1 + (d - S_c) / (D - S_c)        for d >= S_c   (label O: outside S_c, inside D, u in [1, 2))
    u = 2                                at d = D       (label D: no echo)

so that the learnable Gaussian MFs I, O, D live on a fixed axis while their meaning follows the speed,
as the paper's I/O/D levels do. Angles are wrapped to (-180, 180] and fuzzified into NB .. PB. These rules are
the contract's, defined once in ``fnn_torch.contract``.

Sonar conventions of the controller contract: +inf (no return) counts as D, -inf (too close) as 0 m, and
NaN (an invalid reading) as an obstacle at 0 m: fail safe, never open water.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from fnn_torch import contract
from fnn_torch.models import mf as mfs
from fnn_torch.models import mirror as mirrors
from fnn_torch.models.fnn import FNNConfig, FuzzyNeuralNetwork
from fnn_torch.rules import RuleBase, RuleError
from fnn_torch.spec import SonarConfig, VehicleParams

NETWORKS = {  # network -> (inputs, output column of the command)
    "heading": (("S1", "S2", "S3", "T_H"), 0),
    "pitch": (("S3", "S4", "S5", "T_V"), 1),
    "speed": (("S1", "S2", "S3", "S4", "S5"), 2),
}
SONAR_INDEX = {"S1": 0, "S2": 1, "S3": 2, "S4": 3, "S5": 4}
ANGLE_INDEX = {"T_H": 0, "T_V": 1}
#: the networks the mirror negates, whose caution bound can read the rules' evasion less that of their mirror
#: tie-breaks (``AUVNetConfig.tie_bound``, ``AUVController._tie_evasion``)
TIE_BOUND = ("heading", "pitch")
#: ``tie_bound`` of a checkpoint written before the field: the heading's bound alone read it then
LEGACY_TIE_BOUND = ("heading",)


@dataclass(frozen=True)
class AUVNetConfig:
    """Initial membership functions of the three networks (configs/net/*.yaml).

    The default distance MFs do not meet at the label boundaries: I and O cross at u = 0.888 (mu = 0.25),
    d = 0.89 S_c, and O and D at u = 1.821 (mu = 0.11), d = S_c + 0.82 (D - S_c) (``mf_crossings``).
    """

    distance_centres: tuple[float, ...] = (0.3, 1.3, 2.0)  # I, O, D on the normalised axis u in [0, 2]
    distance_sigmas: tuple[float, ...] = (0.5, 0.35, 0.12)
    angle_centres: tuple[float, ...] = (-90.0, -30.0, -10.0, 0.0, 10.0, 30.0, 90.0)  # NB .. PB, degrees
    angle_sigmas: tuple[float, ...] = (40.0, 12.0, 6.0, 5.0, 6.0, 12.0, 40.0)
    order: int = 0  # 0: the paper's consequent weights; 1: first-order TSK consequents
    monotone_speed: bool = True  # train V so that a closer obstacle on any sonar never raises it (order 0 only)
    # mirror symmetry by construction (``models.mirror``): "horizontal" (S1 <-> S2, T_H -> -T_H gives H -> -H),
    # "vertical" (S4 <-> S5, T_V -> -T_V gives P -> -P); the shipped networks are exactly as symmetric as the rules
    mirror: tuple[str, ...] = ()
    # the networks whose command is never less evasive than the expert rules' (``contract.caution``): heading,
    # pitch, speed; the rules, as the rule bases give them, are kept beside the networks for that bound
    caution: tuple[str, ...] = ()
    # with the mirror, the cautious networks whose bound reads the rules' evasion on its mirror-equivariant part
    # (less their tie-breaks': ``AUVController._tie_evasion``), so that the bound keeps the mirror law
    tie_bound: tuple[str, ...] = TIE_BOUND
    # the membership-function family of each network (``models.mf``): {heading: gbell, ...} (``net.mf.heading=gbell``;
    # a network not named keeps the Gaussian), or in Python one name for all three; the widths above are Gaussian
    # sigmas, and another family starts with the same centres and half-maximum widths (``Family.from_gaussian``)
    mf: dict[str, str] = field(default_factory=lambda: dict.fromkeys(NETWORKS, "gaussian"))

    def __post_init__(self) -> None:
        given = dict.fromkeys(NETWORKS, self.mf) if isinstance(self.mf, str) else dict(self.mf)
        unknown = [k for k in given if k not in NETWORKS]
        if unknown:
            raise ValueError(f"AUVNetConfig: mf names the networks {list(NETWORKS)}, got {unknown}")
        for family in given.values():
            mfs.get(str(family))  # an unknown family is refused by name
        object.__setattr__(self, "mf", {name: str(given.get(name, "gaussian")) for name in NETWORKS})
        for c, s, what in ((self.distance_centres, self.distance_sigmas, "distance"),
                           (self.angle_centres, self.angle_sigmas, "angle")):
            if len(c) == 0 or len(c) != len(s):
                raise ValueError(f"AUVNetConfig: {what}_centres and {what}_sigmas need the same number (>= 1) "
                                 f"of MFs, got {len(c)} and {len(s)}")
            if any(not math.isfinite(x) for x in (*c, *s)) or any(x <= 0 for x in s):
                raise ValueError(f"AUVNetConfig: {what} MFs need finite centres and widths > 0")
        if self.monotone_speed and self.order != 0:
            raise ValueError(f"AUVNetConfig: monotone_speed needs order 0 (got order={self.order}); first-order "
                             "consequents cannot guarantee it, so set monotone_speed=false with order=1")
        unknown = [name for name in self.caution if name not in NETWORKS]
        if unknown or len(set(self.caution)) != len(self.caution):
            raise ValueError(f"AUVNetConfig: caution names each of the networks {list(NETWORKS)} at most once, got "
                             f"{list(self.caution)}")
        if any(name not in TIE_BOUND for name in self.tie_bound):
            raise ValueError(f"AUVNetConfig: tie_bound names networks the mirror negates, {list(TIE_BOUND)}, got "
                             f"{list(self.tie_bound)}")
        mirrors.check_planes(self.mirror)
        if self.mirror:
            if self.order != 0:
                raise ValueError(f"AUVNetConfig: mirror needs order 0 (got order={self.order})")
            mirrors.check_symmetric_mfs(self.angle_centres, self.angle_sigmas, "target angle")


class AUVController(nn.Module):
    """command (N, 3) = [H deg, P deg, V m/s] from sonar (N, 5) m, target_angle (N, 2) deg, speed (N, 1) m/s."""

    def __init__(self, rule_bases: dict[str, RuleBase], vehicle: VehicleParams | None = None,
                 sonar: SonarConfig | None = None, net: AUVNetConfig | None = None) -> None:
        super().__init__()
        self.vehicle, self.sonar = vehicle or VehicleParams(), sonar or SonarConfig()
        self.net_config = net or AUVNetConfig()
        v, n = self.vehicle, self.net_config
        contract.check_limit_below_range(v.max_speed_mps, v.max_heading_rate_dps, v.length_m, self.sonar.range_m,
                                         "AUVController")
        limits = {"heading": (-v.max_heading_change_deg, v.max_heading_change_deg),
                  "pitch": (-v.max_pitch_change_deg, v.max_pitch_change_deg),
                  "speed": (v.min_speed_mps, v.max_speed_mps)}
        self.nets = nn.ModuleDict()
        for name, (inputs, _) in NETWORKS.items():
            if name not in rule_bases:
                raise RuleError(f"AUVController: no rule base for the {name} network")
            rb = rule_bases[name]
            _check_rule_base(name, rb, inputs, n, limits[name])
            angle = [i for i in inputs if i.startswith("T_")]
            family = mfs.get(n.mf[name])
            shape = tuple(family.shape.values())
            cfg = FNNConfig(
                n_mfs=rb.n_mfs,
                ranges=tuple((-180.0, 180.0) if i in angle else (0.0, 2.0) for i in inputs),
                order=n.order,
                centres=tuple(n.angle_centres if i in angle else n.distance_centres for i in inputs),
                sigmas=tuple(tuple(family.from_gaussian(s, *shape) for s in (n.angle_sigmas if i in angle
                                                                             else n.distance_sigmas))
                             for i in inputs),
                mf=n.mf[name],
                monotone=(1,) * len(inputs) if name == "speed" and n.monotone_speed else None,
            )
            fnn = FuzzyNeuralNetwork(cfg)
            with torch.no_grad():  # the expert rules become the consequents: the untrained net is a controller
                w0 = torch.as_tensor(rb.consequents(fnn.rule_table.numpy()), dtype=fnn.w.dtype)
                if n.order == 0:
                    fnn.w.copy_(w0[:, None])
                else:
                    fnn.w.zero_()
                    fnn.w[:, -1, 0] = w0  # constant term only: the same expert controller
            if cfg.monotone and fnn.monotone_violation() > 0:  # before any training: say what to change
                raise ValueError(f"AUVNetConfig: monotone_speed needs speed MFs whose order guarantees it, and the "
                                 f"{cfg.mf} start of these distance MFs breaks it by {fnn.monotone_violation():.3g} "
                                 "(a gap between supports, or heavy tails of unequal widths); set "
                                 "net.monotone_speed=false or choose other distance_sigmas")
            self.nets[name] = fnn
        # the expert rules that bound the cautious networks (``contract.caution``): plain attributes, rebuilt from
        # the rule bases, outside the state dict
        self.reference = {name: copy.deepcopy(self.nets[name]).requires_grad_(False) for name in n.caution}
        # the mirror group of each network and the expert's part that is not equivariant (``models.mirror``):
        # plain attributes, rebuilt from the rule bases, outside the state dict
        self.images = {name: mirrors.images(name, inputs, n.mirror) for name, (inputs, _) in NETWORKS.items()}
        self.residual = {}
        for name, group in self.images.items():
            if len(group) > 1:
                fnn = self.nets[name]
                rw = mirrors.residual_consequents(fnn.w.detach()[:, 0].double().numpy(), fnn.rule_table.numpy(),
                                                  fnn.config.n_mfs, group)
                if np.abs(rw).max() > 1e-9:
                    r = copy.deepcopy(fnn).requires_grad_(False)
                    with torch.no_grad():
                        r.w.copy_(torch.as_tensor(rw, dtype=r.w.dtype)[:, None])
                    self.residual[name] = r
        self.register_buffer("lo", torch.tensor([limits[k][0] for k in NETWORKS], dtype=torch.float32))
        self.register_buffer("hi", torch.tensor([limits[k][1] for k in NETWORKS], dtype=torch.float32))
        self.register_buffer("lift", torch.tensor([0.0, -limits["pitch"][0], 0.0]), persistent=False)  # P bound to 0
        self.rule_bases = rule_bases

    # --- preprocessing: the contract's rules (fnn_torch.contract), on tensors -----------------------------
    def limit_distance(self, speed: torch.Tensor) -> torch.Tensor:
        """S_c(V) (eq. 7) of the contract-cleaned speed, (N, 1) metres; a non-finite speed is the top speed."""
        v = self.vehicle
        return contract.limit_distance(contract.clean_speed(speed, v.min_speed_mps, v.max_speed_mps),
                                       v.max_heading_rate_dps, v.length_m)

    def distance_features(self, sonar: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Normalised distances u (N, 5) in [0, 2] (module docstring), fail-safe for inf / NaN readings."""
        big = self.sonar.range_m
        return contract.distance_feature(contract.clean_sonar(sonar, big), self.limit_distance(speed), big)

    @staticmethod
    def wrap(angle_deg: torch.Tensor) -> torch.Tensor:
        """Degrees to (-180, 180]; a non-finite angle counts as 0 (hold the course)."""
        return contract.clean_angle(angle_deg)

    def features(self, sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor) -> dict:
        """Inputs of each network: {'heading': (N, 4), 'pitch': (N, 4), 'speed': (N, 5)}."""
        _check_shapes(sonar, target_angle, speed)
        u = self.distance_features(sonar, speed)  # (N, 5)
        ang = self.wrap(target_angle)  # (N, 2)
        out = {}
        for name, (inputs, _) in NETWORKS.items():
            cols = [u[:, SONAR_INDEX[i]] if i in SONAR_INDEX else ang[:, ANGLE_INDEX[i]] for i in inputs]
            out[name] = torch.stack(cols, dim=1)
        return out

    def forward(self, sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor,
                altitude: torch.Tensor | None = None) -> torch.Tensor:
        """command (N, 3); with ``altitude`` (N, 1) m, P >= 0 below ``vehicle.min_altitude_m`` (contract 2)."""
        feats = self.features(sonar, target_angle, speed)
        raw = torch.cat([self.network(name, feats[name]) for name in NETWORKS], dim=1)  # (N, 3)
        if self.reference:
            raw = self.cautious(feats, raw)
        v = self.vehicle
        return contract.limit_command(raw, self.lo, self.hi, self.lift, sonar, altitude, v.min_altitude_m,
                                      self.sonar.range_m, v.stop(self.sonar))

    def cautious(self, feats: dict, raw: torch.Tensor) -> torch.Tensor:
        """The networks' command ``raw`` (N, 3) no less evasive than the expert rules' (``contract.caution``) in
        the networks of ``net.caution``: the rules' command on the features and on the same features in open
        water (every distance feature at u = 2, every beam at D)."""
        ref, open_water = [], []
        for k, (name, (inputs, _)) in enumerate(NETWORKS.items()):
            if name not in self.reference:
                ref.append(raw[:, k:k + 1])
                open_water.append(raw[:, k:k + 1])
                continue
            x, rules = feats[name], self.reference[name]
            distance = x.new_tensor([i in SONAR_INDEX for i in inputs], dtype=torch.bool)
            x_open = torch.where(distance, 2.0, x)
            ref.append(rules(x))
            open_water.append(rules(x_open) + self._tie_evasion(name, x, x_open))
        return contract.caution(raw, torch.cat(ref, dim=1), torch.cat(open_water, dim=1), self.caution_ramp())

    def bounds_ties(self, name: str) -> bool:
        """Whether network ``name``'s caution bound reads the rules' evasion less their tie-breaks'
        (``net.tie_bound``, with the mirror that gives it residual rules): ``_tie_evasion``."""
        return name in self.net_config.tie_bound and name in self.residual

    def _tie_evasion(self, name: str, x: torch.Tensor, x_open: torch.Tensor):
        """What of the rules' evasion is their tie-breaks (``models.mirror``), r(x) - r(x_open), for the networks
        of ``net.tie_bound`` (the heading with the horizontal mirror, the pitch with the vertical one), else 0.
        Added to the open-water command, it measures the rules' evasion on their equivariant part alone: the bound
        then moves the learned equivariant part, never the tie-breaks, and the shipped heading (pitch) stays exactly
        as mirror-symmetric as the rules (a mirror pair's commands are bound alike)."""
        if not self.bounds_ties(name):
            return 0.0
        r = self.residual[name]
        return r(x) - r(x_open)

    def caution_ramp(self) -> torch.Tensor:
        """``contract.caution``'s ramp (3,): ``CAUTION_RAMP`` in the cautious networks' columns, inf elsewhere."""
        return torch.tensor([r if name in self.reference else math.inf
                             for name, r in zip(NETWORKS, contract.CAUTION_RAMP, strict=True)])

    def network(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Network ``name``'s output (N, 1) on its features x (N, n_in): the mean of chi(g) f(g x) over its mirror
        group, plus the expert's tie-breaks (``models.mirror``); without mirror planes, f(x)."""
        group, net = self.images[name], self.nets[name]
        if len(group) == 1:
            return net(x)
        images = torch.cat([x[:, list(g.perm)] * x.new_tensor(g.sign) for g in group])  # (|G| N, n_in)
        chi = x.new_tensor([g.chi for g in group]).reshape(-1, 1, 1)
        out = (chi * net(images).reshape(len(group), len(x), -1)).mean(dim=0)
        return out + self.residual[name](x) if name in self.residual else out


def _check_shapes(sonar: torch.Tensor, target_angle: torch.Tensor, speed: torch.Tensor) -> None:
    """(N, 5), (N, 2), (N, 1) or a clear error (a (N,) speed would broadcast silently against (N, 5))."""
    if torch.jit.is_tracing():  # ONNX export: the sizes are symbolic there, and the inputs are ours
        return
    n = sonar.shape[0] if sonar.ndim == 2 else "N"
    for name, x, width in (("sonar", sonar, 5), ("target_angle", target_angle, 2), ("speed", speed, 1)):
        if tuple(x.shape) != (n, width):
            raise ValueError(f"AUVController: {name} must have shape ({n}, {width}), got {tuple(x.shape)}")


def _check_rule_base(name, rb: RuleBase, inputs, net: AUVNetConfig, limits) -> None:
    if tuple(rb.inputs) != inputs:
        raise RuleError(f"rule base {rb.name!r} for the {name} network must have inputs {list(inputs)} in this "
                        f"order, got {list(rb.inputs)}")
    for inp, labels in zip(rb.inputs, rb.labels, strict=True):
        want = len(net.angle_centres) if inp.startswith("T_") else len(net.distance_centres)
        if len(labels) != want:
            raise RuleError(f"rule base {rb.name!r}: input {inp} has {len(labels)} labels {list(labels)} but the "
                            f"network config has {want} MFs for it")
    lo, hi = limits
    for label, value in rb.levels.items():
        if not lo - 1e-9 <= value <= hi + 1e-9:
            raise RuleError(f"rule base {rb.name!r}: output level {label} = {value} lies outside the vehicle's "
                            f"limits [{lo:g}, {hi:g}] for the {name} network")


class TorchController:
    """The closed-loop controller signature (numpy in, numpy out) around an ``AUVController``; it reads the
    altimeter (``reads_altitude``) as a contract-2 file does."""

    reads_altitude = True

    def __init__(self, model: AUVController) -> None:
        self.model = model.eval()

    @torch.no_grad()
    def __call__(self, sonar, target_angle, speed, *altitude):
        t = [torch.as_tensor(np.asarray(a, dtype=np.float32)) for a in (sonar, target_angle, speed, *altitude)]
        return self.model(*t).numpy().astype(np.float64)
