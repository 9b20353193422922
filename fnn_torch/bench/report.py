"""What the comparison benchmarks share: a mean with its spread over runs, and writing their JSON and table."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fnn_torch.io import atomic_write_json, atomic_write_text


def spread(values) -> str:
    """``mean (min-max)`` of the values that are not None ("-" if none, the value alone if one)."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{np.mean(values):.1f} ({min(values):g}-{max(values):g})" if len(values) > 1 else f"{values[0]:g}"


def write(out: Path, stem: str, payload: dict, text: str, t0: float) -> None:
    """``out/<stem>.json`` (``payload`` with the machine and the seconds since ``t0``) and ``out/<stem>.md``
    (``text``), then the table and where it went on the console."""
    from fnn_torch.bench.sim import machine

    atomic_write_json(out / f"{stem}.json", {"machine": machine(), **payload, "seconds": time.perf_counter() - t0})
    atomic_write_text(out / f"{stem}.md", text + "\n")
    print(f"machine: {machine()}")
    print(text)
    print(f"wrote {out / f'{stem}.md'} ({time.perf_counter() - t0:.0f} s)")
