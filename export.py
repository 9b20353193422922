"""Export a trained controller to ONNX: ``python export.py <run dir or checkpoint> [-o out.onnx] [--per-network]``.

Writes ``exported.onnx`` (contract fnn_torch.controller/5, the whole controller with its state and the velocity
over ground; /4 with ``--contract 4``, without the escape's memory of a lost side echo; /3 with ``--contract 3``,
without the velocity input either; /2 with ``--contract 2``, the networks alone,
for the runtime's numpy stages; /1 with ``--contract 1`` for a vehicle
without an altimeter; ``exported-1.onnx``, ... when taken) beside the checkpoint after the parity check, or to
``-o``; never overwrites an existing file. ``--fis`` and ``--fcl`` also write the three networks as Sugeno fuzzy
systems beside it, for MATLAB and for IEC 61131-7 tools (``fnn_torch.export.interchange``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", help="a run directory (uses its model.pt) or a checkpoint file")
    ap.add_argument("-o", "--output", help="output path (default: the first free exported[-k].onnx beside the "
                                           "checkpoint)")
    ap.add_argument("--per-network", action="store_true", help="also write heading.onnx, pitch.onnx, speed.onnx")
    ap.add_argument("--fis", action="store_true",
                    help="also write the networks as MATLAB .fis Sugeno systems (heading.fis ...; one file per part of "
                         "a mirrored network: heading_identity.fis, heading_horizontal.fis, heading_residual.fis ...) "
                         "and README-fis.txt, which says how their outputs make the commands")
    ap.add_argument("--fcl", action="store_true",
                    help="also write the networks as IEC 61131-7 FCL function blocks (heading.fcl, pitch.fcl, "
                         "speed.fcl) and README-fcl.txt")
    ap.add_argument("--contract", type=int, choices=(1, 2, 3, 4, 5),
                    help="5 (the default for zero-order networks): the whole controller, the drift correction, "
                         "the sonar hold and the trap escape with its memory of a lost side echo included, with "
                         "state in and out and the velocity over ground as an input; 4: the same without the "
                         "memory; 3: without the velocity input either; 2 (the default for "
                         "first-order networks): the networks alone, inputs sonar, target_angle, speed, altitude "
                         "with the altitude floor; "
                         "1: without the altimeter")
    ap.add_argument("--brake", type=float, metavar="A",
                    help="the deceleration the vehicle can count on, m/s^2 (default: the run's vehicle): the file's "
                         "stop envelope and trap escape brake with it, for a vehicle that slows by drag alone")
    ap.add_argument("--steerage", type=float, metavar="V",
                    help="the speed below which the vehicle cannot turn, m/s (default: the run's vehicle): the "
                         "escape gains way before it turns")
    ap.add_argument("--hold", type=int, metavar="N",
                    help="contracts 3 to 5: the sonar hold in the file, in control periods (default 2, as python "
                         "train.py flies it; 0 = off)")
    args = ap.parse_args(argv)
    if args.hold is not None and args.hold < 0:
        ap.error(f"--hold must be >= 0 control periods, got {args.hold}")
    if args.hold is not None and args.contract in (1, 2):
        ap.error(f"--hold sets the hold inside a contract-3, -4 or -5 file; a contract-{args.contract} file has none "
                 "(the runtime's numpy SonarHold holds for it)")
    from fnn_torch.contract import CONTRACT_V1, CONTRACT_V2, CONTRACT_V3, CONTRACT_V4, CONTRACT_V5
    from fnn_torch.export import interchange
    from fnn_torch.export.onnx import export_controller, export_networks
    from fnn_torch.training.checkpoint import load_checkpoint
    from fnn_torch.training.pipeline import run_id

    src = Path(args.source)
    ckpt = src / "model.pt" if src.is_dir() else src
    try:
        model, _ = load_checkpoint(ckpt)
        changes = {k: v for k, v in (("brake_mps2", args.brake), ("min_steerage_mps", args.steerage)) if v is not None}
        if changes:  # the file states, and its envelope and escape fly, the vehicle it is for
            model.vehicle = model.vehicle.replace(**changes)
        out = Path(args.output) if args.output else _free(ckpt.parent, "exported", ".onnx")
        targets = [out] + ([out.parent / f"{n}.onnx" for n in model.nets] if args.per_network else [])
        kinds = [k for k in interchange.KINDS if getattr(args, k)]
        if kinds:
            targets += [out.parent / f for f in interchange.texts(model, kinds, onnx=out.name)]
        taken = [str(t) for t in targets if t.exists()]
        if taken:  # checked up front, so an export is never left half done
            raise FileExistsError(f"{', '.join(taken)} already exist(s); pass -o with a new path (nothing was "
                                  f"written)")
        contract = (None, CONTRACT_V1, CONTRACT_V2, CONTRACT_V3, CONTRACT_V4, CONTRACT_V5)[args.contract or 0]
        info = export_controller(model, out, run=run_id(ckpt.parent), contract=contract,
                                 hold_periods=2 if args.hold is None else args.hold)
        print(f"wrote {info['path']} ({info['compute_nodes']} compute nodes, opset {info['opset']}, "
              f"parity {info['parity']})")
        if args.per_network:
            for p in export_networks(model, out.parent):
                print(f"wrote {p}")
        if kinds:
            for p in interchange.write(model, out.parent, kinds, onnx=out.name):
                print(f"wrote {p}")
    except (FileNotFoundError, FileExistsError, ValueError, RuntimeError) as err:
        print(f"export.py: {err}", file=sys.stderr)
        return 2
    return 0


def _free(folder: Path, stem: str, suffix: str) -> Path:
    """``folder/stem.suffix``, or the first ``stem-k.suffix`` that does not exist yet."""
    k, path = 0, folder / f"{stem}{suffix}"
    while path.exists():
        k += 1
        path = folder / f"{stem}-{k}{suffix}"
    return path


if __name__ == "__main__":
    sys.exit(main())
