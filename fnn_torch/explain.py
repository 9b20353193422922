"""What learning changed, in words: the membership functions that moved most and the rules whose consequent
changed most, written as linguistic rules.

    python -m fnn_torch.explain runs/<date>/<time> [--top 5]

It compares the run's ``model.pt`` (what ships) with its ``expert.pt`` (the rule base it started from).
Distance MFs live on the normalised axis u (``fnn_torch.contract``); they are also given in metres at the
top speed, where S_c is largest.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fnn_torch import contract
from fnn_torch.models import mirror


def _metres(u: float, s_c: float, d: float) -> float:
    return u * s_c if u < 1 else s_c + (u - 1) * (d - s_c)


def _level(rb, value: float) -> str:
    """``value`` with the output label it is (``TLL (+10.00)``) or is nearest to (``+7.00 (near TLL)``)."""
    name = min(rb.levels, key=lambda k: abs(rb.levels[k] - value))
    return f"{name} ({value:+.2f})" if abs(rb.levels[name] - value) < 0.05 else f"{value:+.2f} (near {name})"


def explain(run_dir: str | Path, top: int = 5) -> str:
    """The report for one run directory, as text."""
    from fnn_torch.models.auv import NETWORKS
    from fnn_torch.training.checkpoint import load_checkpoint

    run_dir = Path(run_dir)
    for name in ("model.pt", "expert.pt"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir / name} not found (is {run_dir} a finished train.py run?)")
    new, _ = load_checkpoint(run_dir / "model.pt")
    old, _ = load_checkpoint(run_dir / "expert.pt")
    v, d = new.vehicle, new.sonar.range_m
    s_c = float(contract.limit_distance(v.max_speed_mps, v.max_heading_rate_dps, v.length_m))
    lines = [f"What training changed in {run_dir} (model.pt against expert.pt)"]
    for net, (inputs, _) in NETWORKS.items():
        a, b = old.nets[net], new.nets[net]
        rb = new.rule_bases[net]
        ca, cb = a.c.detach().numpy(), b.c.detach().numpy()
        sa, sb = a.sigma.detach().numpy(), b.sigma.detach().numpy()
        ha, hb = a.membership.shape.detach().numpy(), b.membership.shape.detach().numpy()
        moves = []
        for i, inp in enumerate(inputs):
            angle = inp.startswith("T_")
            width = 360.0 if angle else 2.0
            for j, label in enumerate(rb.labels[i]):
                score = (abs(cb[i, j] - ca[i, j]) + abs(sb[i, j] - sa[i, j])) / width
                if angle:
                    text = (f"{inp} is {label}: centre {ca[i, j]:+.1f} -> {cb[i, j]:+.1f} deg, "
                            f"width {sa[i, j]:.1f} -> {sb[i, j]:.1f} deg")
                else:
                    metres = f"{_metres(ca[i, j], s_c, d):.1f} -> {_metres(cb[i, j], s_c, d):.1f} m"
                    text = (f"{inp} is {label}: centre u {ca[i, j]:.3f} -> {cb[i, j]:.3f} ({metres} at "
                            f"{v.max_speed_mps:g} m/s), width {sa[i, j]:.3f} -> {sb[i, j]:.3f}")
                for k, name in enumerate(b.membership.family.shape):  # a family's shape constants that moved
                    before, after = float(ha[i, j, k]), float(hb[i, j, k])
                    text += f", {name} {before:.3g} -> {after:.3g}" if abs(after - before) > 1e-6 else ""
                moves.append((score, text))
        family = b.membership.family  # the widths below are the family's sigma (``models.mf``)
        kind = "" if family.name == "gaussian" else f" ({family.name} MFs, MATLAB's {family.matlab})"
        lines.append(f"\n{net} network{kind}: membership functions that moved most")
        lines += [f"  {t}" for s, t in sorted(moves, reverse=True)[:top] if s > 0] or ["  (none moved)"]
        wa, wb = a.w.detach().numpy().reshape(-1), b.w.detach().numpy().reshape(-1)
        table = b.rule_table.numpy()
        group = new.images[net]
        if len(group) > 1:  # what the rule contributes: its mirror-equivariant part and the rules' tie-break
            wb = wb - mirror.residual_consequents(wb, table, b.config.n_mfs, group) + \
                mirror.residual_consequents(wa, table, b.config.n_mfs, group)
            lines.append(f"{net} network: mirror-symmetric by construction ({', '.join(new.net_config.mirror)}); "
                         "each consequent below is the mean over the rule's mirror images")
        if net in new.reference:
            lines.append(f"{net} network: never less evasive than the expert rules (net.caution): where they climb, "
                         "turn or slow, a command short of theirs flies as theirs")
            if new.bounds_ties(net):
                lines.append(f"{net} network: the {'turn' if net == 'heading' else 'climb'} is measured on the rules' "
                             "mirror-symmetric part, so their tie-breaks bind nothing and a mirror pair is bound alike")
        order = np.argsort(-np.abs(wb - wa))[:top]
        unit = "m/s" if net == "speed" else "deg"
        lines.append(f"{net} network: rules whose consequent changed most ({rb.output}, {unit})")
        for r in order:
            if abs(wb[r] - wa[r]) < 1e-6:
                continue
            ante = " and ".join(f"{inp} is {rb.labels[i][table[r, i]]}" for i, inp in enumerate(inputs)
                                if table[r, i] >= 0)
            lo, hi = float(new.lo[NETWORKS[net][1]]), float(new.hi[NETWORKS[net][1]])
            flies = float(np.clip(wb[r], lo, hi))
            beyond = "" if lo - 1e-6 <= wb[r] <= hi + 1e-6 else \
                f", beyond the limits [{lo:g}, {hi:g}]: it flies as {flies:+g} (clipped)"
            lines.append(f"  {ante} -> {_level(rb, wa[r])} became {_level(rb, wb[r])}{beyond}")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a train.py run directory (holds model.pt and expert.pt)")
    ap.add_argument("--top", type=int, default=5, help="how many MFs and rules per network (default 5)")
    args = ap.parse_args(argv)
    try:
        print(explain(args.run, args.top))
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
