"""Mirror symmetry by construction: what is learned turning (or climbing) one way is learned the other way.

Mirroring the world left-right swaps S1 and S2 and negates T_H; a controller that is mirror-equivariant then
negates H and keeps P and V. Up-down, S4 and S5 swap and T_V is negated, and P is negated. For a network f,
the images g of its inputs under the chosen planes form a group G (the identity, each plane's mirror, and
their composition), each with an output sign chi(g) (-1 where g negates the network's output). The network
that ships is

    f(x) = 1/|G| sum_g chi(g) f_theta(g x)  +  r(x),    r = f_e - 1/|G| sum_g chi(g) f_e(g .)

the learned network's equivariant part, plus what of the expert rules f_e is not equivariant: the rule
base's deliberate tie-breaks (hemmed in dead ahead it turns left). Whatever theta is, f(x) - chi(g) f(g x) =
f_e(x) - chi(g) f_e(g x) at every x: the shipped controller is exactly as mirror-symmetric as the expert
rules, and at a situation that is its own mirror image it does what they do. The mirror negates an angle
without wrapping it again: at exactly 180 deg (the goal dead astern), whose image -180 the contract reads
as 180, the shipped heading is the learned network's own (H_theta(180) - H_theta(-180)) / 2 plus the expert's
(H_e(180) + H_e(-180)) / 2, not the expert rules' turn (``tests/test_mirror.py``); one degree off it the law
holds. Mirroring the wrapped angle would need the expert evaluated at both images (two more blocks).

With mirror-symmetric expert MFs (the swapped beams alike, each angle label l the mirror image of label L-1-l),
f_e(g x) is the expert network with its consequents permuted (rule t fires at g x as its image rule fires at
x), so r is one network: the expert's MFs with the consequents w - 1/|G| sum_g chi(g) w[image_g], zero on
every rule but the tie-breaks (``residual_consequents``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: plane -> (the beams it swaps, the target angle it negates, the network whose output it negates, the networks
#: it makes symmetric). Up-down only the pitch network: the seabed below is the altitude floor's, but the speed
#: network reads S5's seabed echo as the usual state of a vehicle near the bottom, and an echo above as rare.
PLANES = {"horizontal": (("S1", "S2"), "T_H", "heading", ("heading", "speed")),
          "vertical": (("S4", "S5"), "T_V", "pitch", ("pitch",))}


@dataclass(frozen=True)
class Image:
    """One element g of a network's mirror group: input i of g x is ``sign[i] * x[perm[i]]``; it scales the
    network's output by ``chi``."""

    perm: tuple[int, ...]
    sign: tuple[float, ...]
    chi: float

    def then(self, other: Image) -> Image:
        """``other`` applied to the images of this one: (other o self) x."""
        return Image(tuple(self.perm[p] for p in other.perm),
                     tuple(s * self.sign[p] for s, p in zip(other.sign, other.perm, strict=True)), self.chi * other.chi)


def check_planes(planes) -> tuple[str, ...]:
    planes = tuple(planes)
    unknown = [p for p in planes if p not in PLANES]
    if unknown or len(set(planes)) != len(planes):
        raise ValueError(f"mirror: planes must be distinct names from {sorted(PLANES)}, got {list(planes)}")
    return planes


def images(network: str, inputs, planes) -> list[Image]:
    """The group G of ``network`` (its ``inputs``, names as in ``NETWORKS``) under ``planes``, identity first;
    a plane that does not act on the network (``PLANES``) leaves it alone (just the identity)."""
    inputs = list(inputs)
    n = len(inputs)
    group = [Image(tuple(range(n)), (1.0,) * n, 1.0)]
    for plane in check_planes(planes):
        (a, b), angle, odd, acts_on = PLANES[plane]
        if network not in acts_on:
            continue
        perm = list(range(n))
        perm[inputs.index(a)], perm[inputs.index(b)] = inputs.index(b), inputs.index(a)
        g = Image(tuple(perm), tuple(-1.0 if i == angle else 1.0 for i in inputs), -1.0 if network == odd else 1.0)
        group = group + [e.then(g) for e in group]
    return group


def rule_images(table, n_mfs, image: Image) -> np.ndarray:
    """phi (R,): with mirror-symmetric MFs, rule r fires at ``image`` x as rule phi[r] fires at x. ``table``
    (R, n_in) holds each rule's label per input; a negated input's label l becomes L-1-l."""
    table = np.asarray(table)
    rows = {tuple(t): r for r, t in enumerate(table.tolist())}
    phi = np.empty(len(table), dtype=np.intp)
    for r, t in enumerate(table.tolist()):
        moved = [0] * len(t)
        for i, (p, s) in enumerate(zip(image.perm, image.sign, strict=True)):
            moved[p] = t[i] if s > 0 else n_mfs[p] - 1 - t[i]
        if tuple(moved) not in rows:
            raise ValueError(f"mirror: the rule {t} has no mirror image {tuple(moved)} in its rule base")
        phi[r] = rows[tuple(moved)]
    return phi


def residual_consequents(w, table, n_mfs, group: list[Image]) -> np.ndarray:
    """r's consequents (R,): w less its equivariant projection 1/|G| sum_g chi(g) w[phi_g^-1] (module docstring)."""
    w = np.asarray(w, dtype=np.float64)
    projected = np.zeros_like(w)
    for g in group:
        phi = rule_images(table, n_mfs, g)
        projected += g.chi * w[np.argsort(phi)]  # f_e(g x) = sum_s w[phi^-1(s)] mu_s(x) / sum mu
    return w - projected / len(group)


def check_symmetric_mfs(centres, sigmas, what: str) -> None:
    """Angle MFs whose label l is the mirror image of label L-1-l (the residual network needs them)."""
    c, s = np.asarray(centres, float), np.asarray(sigmas, float)
    if not (np.allclose(c, -c[::-1], atol=1e-9) and np.allclose(s, s[::-1], atol=1e-9)):
        raise ValueError(f"mirror: the {what} MFs must be mirror images of each other (centre l = -centre L-1-l, "
                         f"width l = width L-1-l), got centres {list(c)} and widths {list(s)}")
