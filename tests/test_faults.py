"""Fault sweeps: each fault level is really applied, and the table / figure are written."""

import json

import numpy as np

from fnn_torch.faults import fault_sweep, write_report
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.scenarios import paper


def test_total_dropout_blinds_the_controller_and_none_does_not(tmp_path):
    rows = fault_sweep({"apf": PotentialField()}, [paper("horizontal")],
                       levels={"dropout_prob": (0.0, 1.0), "latency_steps": (0, 1)})
    by = {(r["fault"], r["level"]): r for r in rows}
    assert by[("dropout_prob", "0.0")]["success"] == 1.0
    assert by[("dropout_prob", "1.0")]["collision"] == 1.0  # every reading lost reads D: it flies straight in
    assert ("combined", "noise 1 m + 10 % dropout + 0.3 m/s") in by and ("latency_steps", "1") in by
    assert all(r["episodes"] == 1 for r in rows)
    write_report(rows, tmp_path)
    assert json.loads((tmp_path / "faults.json").read_text()) == rows
    assert "| apf | dropout_prob | 1.0 | 0.00 | 1.00 |" in (tmp_path / "faults.md").read_text()
    assert (tmp_path / "faults.png").stat().st_size > 1000


def test_scaling_bench_rule_grids_span_81_to_3125_rules():
    from fnn_torch.bench.scaling import RULE_GRIDS

    counts = [int(np.prod(g)) for g in RULE_GRIDS]
    assert min(counts) == 81 and max(counts) == 3125
