"""Fault sweeps: each fault level is really applied, and the table / figure are written."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from fnn_torch.faults import fault_sweep, write_report
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.scenarios import paper, suite


def test_total_dropout_blinds_the_controller_and_none_does_not(tmp_path):
    rows = fault_sweep({"apf": PotentialField()}, [paper("horizontal")],
                       levels={"dropout_prob": (0.0, 1.0), "latency_steps": (0, 1)})
    by = {(r["fault"], r["level"]): r for r in rows}
    assert by[("dropout_prob", "0.0")]["success"] == 1.0
    assert by[("dropout_prob", "1.0")]["collision"] == 1.0  # every reading lost reads D: it flies straight in
    combined = "noise 1 m + 10 % dropout + 0.3 m/s + log 0.05 m/s, 10 % unlocked"
    assert ("combined", combined) in by and ("latency_steps", "1") in by
    assert by[("latency_steps", "0")]["success"] == by[("dropout_prob", "0.0")]["success"]  # the same clean run
    assert all(r["episodes"] == 1 for r in rows)
    name = paper("horizontal").name
    assert by[("dropout_prob", "1.0")]["missed"] == [f"{name}|dropout_prob=1.0: collision"]  # each miss, named
    assert by[("dropout_prob", "0.0")]["missed"] == [] and by[("latency_steps", "0")]["missed"] == []
    assert all(len(r["missed"]) == round((1 - r["success"]) * r["episodes"]) for r in rows)
    write_report(rows, tmp_path)
    assert json.loads((tmp_path / "faults.json").read_text()) == rows
    assert "| apf | dropout_prob | 1.0 | 0.00 | 1.00 |" in (tmp_path / "faults.md").read_text()
    assert (tmp_path / "faults.png").stat().st_size > 1000


def test_a_sweep_with_a_second_process_gives_the_same_rows(tmp_path):
    """Every second controller sweeps in the background process (an ONNX one travels as its file's bytes)."""
    from fnn_torch.background import Background
    from fnn_torch.export.onnx import export_controller
    from fnn_torch.models.auv import AUVController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.runtime import HeldController, OnnxController
    from fnn_torch.sim.controllers import StraightToGoal

    rules = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
    export_controller(AUVController(parse_rule_bases(rules, ("heading", "pitch", "speed"))), tmp_path / "expert.onnx",
                      run="test")
    controllers = {"expert": HeldController.wrap(OnnxController.load(tmp_path / "expert.onnx")),
                   "apf": PotentialField(), "straight": StraightToGoal()}
    args = ([paper("horizontal"), paper("vertical")],)
    kw = {"levels": {"noise_std_m": (0.0, 2.0), "current_mps": (0.5,), "latency_steps": (0, 2)}}
    alone = fault_sweep(controllers, *args, **kw)
    with Background() as background:
        assert fault_sweep(controllers, *args, **kw, background=background) == alone
    assert [r["controller"] for r in alone][:: len(alone) // 3] == ["expert", "apf", "straight"]


def test_scaling_bench_rule_grids_span_81_to_3125_rules():
    from fnn_torch.bench.scaling import RULE_GRIDS

    counts = [int(np.prod(g)) for g in RULE_GRIDS]
    assert min(counts) == 81 and max(counts) == 3125


def test_the_robustness_target_under_the_combined_fault_over_1000_draws():
    """The expert rules behind the sonar hold under the combined fault (1 m noise, 10 % dropouts, 0.3 m/s)
    collide rarely, as a rate over independent draws, not one lucky seed; flown through the batched numpy
    graph (``export.reference``, the ONNX file's math; the shipped file itself is bounded in ``test_shipped``).

    N = 1000 flights (the 20 calm non-trap suite scenarios, 50 draws each), at most k = 11 collisions.
    For a true rate p the count is Binomial(N, p): p = 0.5 % passes with probability P(X <= 11 | N, 0.005) =
    0.995, and p = 3 % fails with P(X > 11 | N, 0.03) > 0.9999 (mean 30). The same network on raw readings,
    whose rate is about 5 %, must fail the bound: the hold is what meets it.
    """
    import yaml

    from fnn_torch.export.graph import CompactController
    from fnn_torch.export.reference import NumpyGraph
    from fnn_torch.faults import COMBINED, disturbance
    from fnn_torch.models.auv import NETWORKS, AUVController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.runtime import HeldController, SonarHold
    from fnn_torch.sim.episode import run_episodes

    n, k = 1000, 11
    cdf = lambda p: sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))  # noqa: E731
    assert cdf(0.005) >= 0.99 and 1 - cdf(0.03) >= 0.9999  # the bound's calculation
    rules = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/rule_base/expert.yaml").read_text())
    expert = NumpyGraph(CompactController(AUVController(parse_rule_bases(rules, tuple(NETWORKS)))), np.float32)
    base = [s for s in suite(disturbed=False) if not s.trap]
    flights = [replace(s, disturbance=disturbance(s, **COMBINED)) for s in base for _ in range(n // len(base))]
    held = run_episodes(flights, HeldController(expert, SonarHold(50.0, 1.0, 2)), seed=1, path_ratio=False)
    raw = run_episodes(flights, expert, seed=1, path_ratio=False)
    assert len(flights) == n
    assert held.metrics["collided"].sum() <= k
    assert raw.metrics["collided"].sum() > k
