"""The leave-one-family-out benchmark (``bench.generalise --leave-out``, ``bench.leave_out``): a real sweep of
train.py through the joblib launcher with a family held out, judged by flying that family."""

import json

import pytest

from fnn_torch.bench import generalise, leave_out
from fnn_torch.runtime import HeldController, OnnxController, TrapEscape
from fnn_torch.sim.episode import run_episodes


def test_a_leave_one_out_sweep_trains_without_the_family_and_flies_it(smoke, tmp_path):
    """One seed of the smoke config with ``climb`` held out, two worlds: the run's config holds it out, the table
    counts what flying the same flights with the run's files shows, and the verdict follows the line."""
    out = tmp_path / "bench"
    got = generalise.main(["--leave-out", "climb", "--seeds", "0", "--jobs", "1", "--worlds", "2",
                           "--override", "experiment=smoke", "--override", f"data.root={smoke.data}", "-o", str(out)])
    (row,) = got["leave_out"]
    assert row["seed"] == 0 and row["hold_out"] == ["climb"] and list(row["families"]) == ["climb"]
    saved = json.loads((out / "generalise.json").read_text())
    assert saved["leave_out"] == json.loads(json.dumps(got["leave_out"]))
    assert "closed_loop.hold_out=[climb]" in saved["leave_out_command"]
    flights = generalise.family_flights("climb", 2)
    for who, file in (("controller", "controller.onnx"), ("expert", "expert.onnx")):
        stack = TrapEscape.wrap(HeldController.wrap(OnnxController.load(f"{row['run']}/{file}")))
        here = run_episodes(flights, stack, seed=generalise.SEED, path_ratio=False).metrics
        mine = row["families"]["climb"][who]
        assert (mine["goals"], mine["collisions"]) == (int(here["reached"].sum()), int(here["collided"].sum()))
    v = got["leave_out_verdicts"]["climb"]
    assert v["met"] == (v["controller"]["collisions"] <= v["expert"]["collisions"]
                        and v["controller"]["goals"] >= v["expert"]["goals"])
    assert "| climb | climb_over | 1 | 4 |" in (out / "generalise.md").read_text()
    # judged again from the finished sweep, the same rows; launched again into it, refused before any work
    assert generalise.main(["--sweep", str(out / "leave_out"), "--worlds", "2"])["leave_out"] == got["leave_out"]
    with pytest.raises(SystemExit):
        generalise.main(["--leave-out", "climb", "--seeds", "0", "-o", str(out)])


def test_the_verdict_is_the_mean_over_seeds_against_the_expert():
    def row(fam, goals, hits, goals_e, hits_e):
        return {"hold_out": [fam], "families": {fam: {
            "controller": {"goals": goals, "collisions": hits, "timeouts": 0},
            "expert": {"goals": goals_e, "collisions": hits_e, "timeouts": 0}}}}

    rows = [row("arch", 10, 1, 9, 0), row("arch", 8, 0, 9, 0), row("gap", 9, 0, 9, 1), row("gap", 9, 1, 9, 0)]
    v = leave_out.verdicts(rows)
    assert v["arch"]["controller"] == {"goals": 9.0, "collisions": 0.5, "timeouts": 0.0}
    assert not v["arch"]["met"]  # as many goals on average, more collisions
    assert v["gap"]["met"] and v["gap"]["seeds"] == 2  # equal on both


def test_the_families_a_sweep_can_hold_out_are_those_the_run_trains_on():
    """The default run trains on the families with counts of their own but the traps (``traps_per_generation``
    is 0) and on none of the others (``closed_loop.families`` are 0); a family given worlds joins, one at 0
    worlds or held out does not."""
    from fnn_torch.sim.families import ADDED, FAMILIES, TRAINING

    assert leave_out.trained_families() == [f for f in FAMILIES if f in TRAINING and f != "trap"]
    other = leave_out.trained_families(["closed_loop.families.arch=1", "closed_loop.hold_out=[wall]",
                                        "closed_loop.climbs_per_generation=0"])
    assert set(FAMILIES) - set(other) == (set(ADDED) - {"arch"}) | {"trap", "wall", "climb"}
