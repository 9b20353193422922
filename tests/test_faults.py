"""Fault sweeps: each fault level is really applied, and the table / figure are written."""

import json

import numpy as np

from fnn_torch.faults import fault_sweep, write_report
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.scenarios import paper, suite


def test_total_dropout_blinds_the_controller_and_none_does_not(tmp_path):
    rows = fault_sweep({"apf": PotentialField()}, [paper("horizontal")],
                       levels={"dropout_prob": (0.0, 1.0), "latency_steps": (0, 1)})
    by = {(r["fault"], r["level"]): r for r in rows}
    assert by[("dropout_prob", "0.0")]["success"] == 1.0
    assert by[("dropout_prob", "1.0")]["collision"] == 1.0  # every reading lost reads D: it flies straight in
    assert ("combined", "noise 1 m + 10 % dropout + 0.3 m/s") in by and ("latency_steps", "1") in by
    assert by[("latency_steps", "0")]["success"] == by[("dropout_prob", "0.0")]["success"]  # the same clean run
    assert all(r["episodes"] == 1 for r in rows)
    write_report(rows, tmp_path)
    assert json.loads((tmp_path / "faults.json").read_text()) == rows
    assert "| apf | dropout_prob | 1.0 | 0.00 | 1.00 |" in (tmp_path / "faults.md").read_text()
    assert (tmp_path / "faults.png").stat().st_size > 1000


def test_scaling_bench_rule_grids_span_81_to_3125_rules():
    from fnn_torch.bench.scaling import RULE_GRIDS

    counts = [int(np.prod(g)) for g in RULE_GRIDS]
    assert min(counts) == 81 and max(counts) == 3125


def test_the_robustness_target_no_collision_under_the_combined_fault():
    """Issue 5's target: noise 1 m + 10 % dropout + 0.3 m/s current on the suite's non-trap scenarios, each
    flown three times with its own draws, as ``python -m fnn_torch.evaluate --faults`` flies them: the expert
    network behind the default SonarHold never collides; the same network on raw readings does (so the fault
    is real and the hold is what answers it). Over 400 draws the held expert still collides in 2 (README)."""
    from pathlib import Path

    import yaml

    from fnn_torch.models.auv import NETWORKS, AUVController, TorchController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.runtime import HeldController, SonarHold

    rules = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/rule_base/expert.yaml").read_text())
    expert = TorchController(AUVController(parse_rule_bases(rules, tuple(NETWORKS))))
    rows = fault_sweep({"held": HeldController(expert, SonarHold(50.0, 1.0, 2)), "raw": expert},
                       levels={"latency_steps": ()}, repeats=3, seed=0)
    combined = {r["controller"]: r for r in rows if r["fault"] == "combined"}
    assert combined["held"]["episodes"] == 3 * len([s for s in suite(disturbed=False) if not s.trap])
    assert combined["held"]["collision"] == 0.0 and combined["held"]["success"] == 1.0
    assert combined["raw"]["collision"] > 0.0
