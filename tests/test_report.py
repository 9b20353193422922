"""The results pages are written from the measurements (``python -m fnn_torch.report``): the committed pages
are what the command writes from the committed JSON, and a table's cells are those of its JSON."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fnn_torch import report

ROOT = Path(__file__).resolve().parents[1]


def test_the_pages_are_what_the_report_writes_from_the_committed_json():
    """docs/results.md and the README's block between the markers: a number cannot drift from its source."""
    assert report.write(check=True) == [], "run python -m fnn_torch.report (the pages differ from docs/data/)"
    readme = report.README.read_text()
    assert readme.count(report.BEGIN) == 1 and readme.count(report.END) == 1
    block = readme[readme.index(report.BEGIN):readme.index(report.END) + len(report.END)]
    assert block == report.readme_block(report.load())


def test_every_table_names_its_command_commit_date_and_machine():
    data = report.load()
    assert {"suite", "learning"} <= set(data)  # the README's block
    for name, d in data.items():
        p = d.get("provenance") or {}
        assert p.get("command", "").startswith("python ") and re.fullmatch(r"[0-9a-f]{40}", p.get("commit") or ""), name
        assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", p["date"]) and d.get("machine"), name
    page = report.RESULTS.read_text()
    assert page.count("*Source:* `python ") == len([s for s in report.SECTIONS if s.name in data])


def test_the_readme_is_short_and_carries_no_commit_outside_the_generated_block():
    readme = report.README.read_text()
    assert len(readme.splitlines()) <= 300
    outside = readme[:readme.index(report.BEGIN)] + readme[readme.index(report.END):]
    assert not re.findall(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b", outside)
    page = "\n".join(line for line in report.RESULTS.read_text().splitlines() if not line.startswith("*Source:*"))
    assert not re.findall(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b", page)


def episode(reached: bool, collided: bool, clearance: float) -> dict:
    return {"reached": reached, "collided": collided, "timeout": not (reached or collided),
            "min_clearance_m": clearance}


def metrics(**episodes) -> dict:
    """A small hand-made ``evaluate`` metrics.json: per controller, its flights and the summary of them."""
    out = {}
    for name, flights in episodes.items():
        e = dict(zip(("wall", "wall+disturbed", "u_trap"), flights, strict=True))
        goal = sum(f["reached"] for f in flights)
        out[name] = {"episodes": e, "summary": {
            "episodes": len(flights), "goal": goal, "collision": sum(f["collided"] for f in flights),
            "timeout": sum(f["timeout"] for f in flights), "stalled": 1,
            "mean_min_clearance_m": sum(f["min_clearance_m"] for f in flights) / len(flights),
            "mean_path_ratio": 1.104}}
    return out


def test_an_evaluation_table_has_the_json_cells_the_files_first():
    d = metrics(teacher=[episode(True, False, 9.0)] * 3,
                trained=[episode(True, False, 6.0), episode(False, True, 0.3), episode(False, False, 2.4)])
    table = report.controllers_table(d).splitlines()
    assert table[2] == "| trained (`controller.onnx`) | 3 | 1 | 1 | 1 | 1 | 2.9 | 1.10 |"
    assert table[3] == "| privileged teacher (sees the whole world) | 3 | 3 | 0 | 0 | 1 | 9.0 | 1.10 |"
    short = report.controllers_table(d, "short").splitlines()
    assert short[2] == "| trained (`controller.onnx`) | 3 | 1 | 1 | 1 | 2.9 |"
    flights = report.flights_table(d).splitlines()
    assert flights[0] == "| flight | trained (`controller.onnx`) |"  # the two files only
    assert flights[3:] == ["| wall+disturbed | collision; 0.3 m |", "| u_trap | timeout; 2.4 m |"]
    assert report.missed_line(d) == ("Flights without the goal: trained (`controller.onnx`): "
                                     "wall+disturbed (collision), u_trap (timeout).")


def bench(ort_1024_per_s: float) -> dict:
    """A small hand-made bench.json: the simulator, the runtime's latency and two batch sizes."""
    return {"machine": "test machine", "sim": {"vehicles": 4096, "batched_vehicle_steps_per_s": 400_000.0,
                                              "loop_vehicle_steps_per_s": 1000.0, "ratio": 400.0},
            "runtime": {"latency": {"onnx_controller_step_us": 20.0, "one_node_onnx_us": 8.0,
                                    "ratio_step_to_one_node": 2.5, "held_step_us": 30.0},
                        "throughput": {"64": {"ort_per_s": 500_000.0, "numpy_per_s": 100_000.0, "ratio": 5.0},
                                       "1024": {"ort_per_s": ort_1024_per_s, "numpy_per_s": 300_000.0,
                                                "ratio": ort_1024_per_s / 300_000.0}}}}


def test_the_speed_table_marks_a_missed_goal_missed():
    rows = {line.split(" | ")[0]: line for line in report.bench_section(bench(900_000.0)).splitlines()}
    assert rows["| ORT decisions/s, batch 1024"].endswith("| 3.00 | ORT >= numpy: met; >= 2M/s: **missed** |")
    assert rows["| OnnxController.step, batch 1"].endswith("| 2.50 | <= 3: met |")
    assert rows["| simulator, batched closed loop (4096 vehicles, 10 obstacles)"].endswith(
        "| 400x | >= 50x, >= 300k/s: met |")
    met = report.bench_section(bench(2_100_000.0))
    assert "**missed**" not in met and ">= 2M/s: met" in met


def test_a_json_without_provenance_says_so_and_one_with_it_names_all_four():
    assert report.provenance_line({}) == ("*Source:* command not recorded; commit not recorded; date not recorded; "
                                          "machine: not recorded.")
    d = {"machine": "m1", "provenance": {"command": "python -m fnn_torch.bench", "commit": "0123456789abcdef",
                                         "dirty": True, "date": "2026-01-02 03:04 UTC"}}
    assert report.provenance_line(d) == ("*Source:* `python -m fnn_torch.bench`; commit `0123456789` with "
                                         "uncommitted changes; 2026-01-02 03:04 UTC; machine: m1.")


def test_the_provenance_names_the_train_command_of_each_run_it_flew(tmp_path):
    from fnn_torch.bench.report import provenance

    run = tmp_path / "runs" / "a"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("- seed=2\n- '+scenario.waypoints=[[250,350,200]]'\n")
    p = provenance(f"python -m fnn_torch.evaluate {run}/controller.onnx --scenario edge")
    assert p["runs"] == {str(run): "python train.py seed=2 '+scenario.waypoints=[[250,350,200]]'"}
    assert f"; `{run}` from `python train.py seed=2 " in report.provenance_line({"provenance": p})


def test_record_keeps_the_json_a_command_wrote_with_its_provenance_and_figures(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "fig.png").write_bytes(b"png")
    script = (f"import json, pathlib; pathlib.Path({str(out / 'x.json')!r}).write_text(json.dumps({{'a': 1}}));"
              f"print('wrote {out / 'x.md'}')")
    data = tmp_path / "docs" / "data"
    path = report.record("probe", ["python", "-c", script], ["fig.png"], data_dir=data)
    d = json.loads(path.read_text())
    assert path == data / "probe.json" and d["a"] == 1 and d["machine"]
    assert d["provenance"]["command"].startswith("python -c ") and len(d["provenance"]["commit"]) == 40
    assert d["figures"] == ["docs/figures/probe_fig.png"] and (tmp_path / "docs/figures/probe_fig.png").exists()
    with pytest.raises(RuntimeError, match="exited with 3; nothing recorded"):
        report.record("probe", ["python", "-c", "raise SystemExit(3)"], data_dir=data)


def test_a_results_block_is_replaced_between_its_markers_only():
    text = f"above\n{report.BEGIN}\nold\n{report.END}\nbelow\n"
    assert report.with_block(text, f"{report.BEGIN}\nnew\n{report.END}") == (
        f"above\n{report.BEGIN}\nnew\n{report.END}\nbelow\n")
    with pytest.raises(ValueError, match="no <!-- results:begin -->"):
        report.with_block("no markers", "x")


def test_the_report_never_imports_torch():
    code = "import fnn_torch.report as r, sys; r.results_page(r.load()); assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
