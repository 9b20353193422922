"""The learning benchmark's flight list: calm scenarios once, disturbed ones once per draw."""

from __future__ import annotations

import pytest

from fnn_torch.bench.learning import with_draws
from fnn_torch.sim.scenarios import validation_set


def test_with_draws_flies_each_disturbed_scenario_once_per_draw():
    scenarios = validation_set()
    calm = [s for s in scenarios if not s.disturbed]
    flights = with_draws(scenarios, 3)
    assert len(flights) == len(calm) + 3 * (len(scenarios) - len(calm))
    assert [s.name for s in flights[:len(calm)]] == [s.name for s in calm]
    for s in scenarios:
        assert sum(f is s for f in flights) == (3 if s.disturbed else 1), s.name
    assert with_draws(scenarios, 1) == calm + [s for s in scenarios if s.disturbed]


@pytest.mark.parametrize("draws", [0, -1, 1.5, True, None, "3"])
def test_with_draws_refuses_a_count_that_is_not_a_positive_integer(draws):
    with pytest.raises(ValueError, match="draws must be an integer >= 1"):
        with_draws(validation_set(), draws)


def _row(controller, fault, level, success):
    return {"controller": controller, "fault": fault, "level": level, "episodes": 60, "success": success,
            "collision": 1.0 - success}


def test_short_levels_names_each_level_where_the_trained_controller_reached_fewer_goals():
    from fnn_torch.bench.learning import short_levels

    rows = [_row("trained", "noise_std_m", 1.0, 1.0), _row("trained", "noise_std_m", 2.0, 59 / 60),
            _row("trained", "dropout_prob", 0.3, 1.0),
            _row("expert", "noise_std_m", 1.0, 59 / 60), _row("expert", "noise_std_m", 2.0, 1.0),
            _row("expert", "dropout_prob", 0.3, 1.0)]
    assert short_levels(rows) == ["noise_std_m 2.0"]
    assert short_levels([r for r in rows if r["fault"] != "noise_std_m" or r["level"] != 2.0]) == []


def test_the_table_lists_the_short_levels_of_each_run():
    from fnn_torch.bench.learning import table

    sets = {f"{k}_{who}": {"collision": 0, "success": 10, "flights": 10, "mean_time_s": 100.0,
                           "p5_clearance_m": 2.0} for k in ("validation", "suite", "edge", "faults")
            for who in ("trained", "expert")}
    runs = [{"run": "runs/a", **sets, "faults_success_never_lower": True, "faults_short_levels": []},
            {"run": "runs/b", **sets, "faults_success_never_lower": False,
             "faults_short_levels": ["noise_std_m 2.0", "combined x"]}]
    text = table(runs)
    assert "| fault sweep: success never lower at any level | 1 of 2 runs | |" in text
    assert "with the escape" not in text  # flown without it: no cost row
    for r, change in zip(runs, (0.01, 0.03), strict=True):
        r["suite_trained"] = r["suite_trained"] | {"escape_time_change": change}
        r["suite_expert"] = r["suite_expert"] | {"escape_time_change": 0.0}
    assert ("| suite: time to goal with the escape against the hold alone, on flights both reach, % | 2.0 (1-3) | "
            "0.0 (0-0) |") in table(runs)
    assert text.endswith("Fault levels where the trained controller reached fewer goals: b: noise_std_m 2.0, "
                         "combined x.")


def test_the_mean_over_runs_misses_a_level_only_where_the_runs_lose_goals_on_average():
    """One run one goal short at a level where another is one goal ahead is even on average: not lower; a
    level where the runs lose more than they gain is named. Results without per-level goals (older files)
    give no such row."""
    from fnn_torch.bench.learning import level_goals, short_on_average, table

    def run(name, noise, dropout):
        rows = [_row("trained", "noise_std_m", 2.0, noise / 60), _row("trained", "dropout_prob", 0.3, dropout / 60),
                _row("expert", "noise_std_m", 2.0, 59 / 60), _row("expert", "dropout_prob", 0.3, 59 / 60)]
        return {"run": name, "faults_level_goals": level_goals(rows)}

    assert run("a", 58, 60)["faults_level_goals"] == [{"level": "noise_std_m 2.0", "trained": 58, "expert": 59},
                                                       {"level": "dropout_prob 0.3", "trained": 60, "expert": 59}]
    assert short_on_average([run("a", 58, 60), run("b", 60, 59)]) == []
    assert short_on_average([run("a", 58, 58), run("b", 60, 59)]) == ["dropout_prob 0.3"]
    # a mean, not a median: -3, +1, +1 goals at the noise level is below on average, though two runs are ahead
    assert short_on_average([run("a", 56, 59), run("b", 60, 59), run("c", 60, 59)]) == ["noise_std_m 2.0"]
    assert short_on_average([run("a", 58, 60), {"run": "old"}]) is None
    # levels are matched by name, in any order; runs swept at other levels are refused
    swapped = run("b", 60, 59) | {"faults_level_goals": run("b", 60, 59)["faults_level_goals"][::-1]}
    assert short_on_average([run("a", 58, 58), swapped]) == ["dropout_prob 0.3"]
    other = {"run": "c", "faults_level_goals": [{"level": "current_mps 0.5", "trained": 60, "expert": 60}]}
    with pytest.raises(ValueError, match=r"different fault levels: \['current_mps 0.5', 'dropout_prob 0.3'"):
        short_on_average([run("a", 58, 58), other])
    sets = {f"{k}_{who}": {"collision": 0, "success": 10, "flights": 10, "mean_time_s": 100.0,
                           "p5_clearance_m": 2.0} for k in ("validation", "suite", "edge", "faults")
            for who in ("trained", "expert")}
    runs = [{**sets, **run("runs/a", 58, 58), "faults_success_never_lower": False, "faults_short_levels": []},
            {**sets, **run("runs/b", 60, 59), "faults_success_never_lower": True, "faults_short_levels": []}]
    assert "| fault sweep: mean goals over the runs not lower at any level | no: dropout_prob 0.3 | |" in table(runs)
    runs[0] |= run("runs/a", 60, 60)
    assert "| fault sweep: mean goals over the runs not lower at any level | yes | |" in table(runs)
    assert "mean goals over the runs" not in table([{**r, "faults_level_goals": []} for r in runs])


def _run(root, name: str, seed: int, overrides=("seed=0",)):
    run = root / name / ".hydra"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"seed: {seed}\nplots: true\n")
    (run / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    return str(root / name)


def test_a_comparison_over_seeds_refuses_one_seed_twice(tmp_path):
    from fnn_torch.bench import learning, report

    a, b = _run(tmp_path, "a", 0), _run(tmp_path, "b", 0)
    with pytest.raises(ValueError, match=r"both seed 0"):
        report.check_runs([a, b])
    with pytest.raises(ValueError, match=r"given twice"):
        report.check_runs([a, a + "/"])
    with pytest.raises(SystemExit) as exit_:  # before any flight: the runs hold no controller at all
        learning.main([a, b, "-o", str(tmp_path / "out")])
    assert exit_.value.code == 2 and not (tmp_path / "out").exists()


def test_a_smoke_run_is_named_in_a_warning_and_a_default_run_is_not(tmp_path):
    from fnn_torch.bench import report

    runs = [_run(tmp_path, "a", 0), _run(tmp_path, "b", 1, ("experiment=smoke",)), _run(tmp_path, "c", 2)]
    assert report.check_runs(runs) == [f"warning: {runs[1]} is a smoke run (experiment=smoke): its numbers say "
                                       "little about the default"]
