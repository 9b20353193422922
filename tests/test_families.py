"""World families (``sim.families``): named, seeded and tagged; their worlds are reproducible, start and end in
open water, and put something in the way."""

import numpy as np
import pytest

from fnn_torch.sim.controllers import StraightToGoal
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.families import ADDED, DEMANDS, FAMILIES, PLANES, TRAINING, draw, family
from fnn_torch.sim.typical import KINDS
from fnn_torch.sim.world import World

#: families whose worlds may leave the straight line open: a hole on the track (the arch asks the vehicle to hold
#: its course through it), a corridor's mouth, and the typical kinds, whose obstacles lie beside, above or below
#: the line as often as on it (the others always block it)
OPEN_ON_THE_TRACK = {"arch", "passage", *KINDS}


def test_the_registry_holds_the_training_kinds_and_the_held_out_ones():
    assert set(TRAINING) == {*KINDS, "passage", "trap", "climb", "clutter"} <= set(FAMILIES)
    assert set(ADDED) == set(FAMILIES) - set(TRAINING) and len(ADDED) >= 9
    assert {d for f in FAMILIES.values() for d in f.demands} == set(DEMANDS)  # every demand is some family's
    assert {"pass_under"} <= {d for name in ADDED for d in FAMILIES[name].demands}
    for f in FAMILIES.values():
        assert f.plane in PLANES and f.doc


def test_a_bad_registration_and_an_unknown_family_are_clear_errors():
    with pytest.raises(ValueError, match="plane must be one of"):
        family("x", "sideways", ("turn",), "")
    with pytest.raises(ValueError, match="demands of"):
        family("x", "free", ("fly",), "")
    with pytest.raises(ValueError, match="registered already"):
        family("trap", "free", ("turn",), "")(lambda rng, k: None)
    with pytest.raises(ValueError, match=r"unknown world family 'tunnel'; the families are \['ahead'"):
        draw("tunnel", 0, 1)


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_a_draw_is_reproducible_new_for_another_seed_and_named_by_its_family(name):
    a, b, c = draw(name, 3, 4), draw(name, 3, 4), draw(name, 4, 4)
    assert a == b and a != c
    assert [w.name.split(":")[0] for w in a] == [f"{name} {k}" for k in range(4)]
    assert all(w.plane == FAMILIES[name].plane or FAMILIES[name].plane == "either" for w in a)
    assert all(w.family == name for w in a)


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_world_starts_and_ends_clear_and_blocks_the_straight_line(name):
    worlds = draw(name, 11, 6)
    world = World([w.env for w in worlds])
    for k, w in enumerate(worlds):
        clear = world.clearance(np.array([k, k]), np.array([w.start, w.goal], dtype=float))
        assert (clear > 5.0).all(), (w.name, clear)
    straight = run_episodes(worlds, StraightToGoal(), path_ratio=False).metrics
    if name not in OPEN_ON_THE_TRACK:
        assert straight["collided"].all(), [w.name for w, hit in zip(worlds, straight["collided"], strict=True)
                                           if not hit]


def test_the_readme_lists_every_family_as_registered():
    """The table of world families (docs/scenarios.md) is the registry's: name, plane, demands and summary."""
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    for f in FAMILIES.values():
        row = f"| `{f.name}` | {f.plane} | {', '.join(f.demands)} | {f.doc} |"
        assert row in readme, row


def test_the_generalisation_bench_counts_what_the_flights_show(smoke, tmp_path):
    """``bench.generalise`` on the session's smoke run, two families, two worlds each (calm and disturbed): its
    counts are those of flying the same flights here, it writes its JSON and table, and the table says which
    family the run trained on."""
    import json

    from fnn_torch.bench import generalise
    from fnn_torch.runtime import HeldController, OnnxController, TrapEscape

    got = generalise.main([str(smoke.out), "--worlds", "2", "--families", "overhang", "passage", "-o", str(tmp_path)])
    saved = json.loads((tmp_path / "generalise.json").read_text())
    assert saved["results"] == json.loads(json.dumps(got["results"]))
    flights = generalise.family_flights("overhang", 2)
    assert len(flights) == 4 and sum(s.disturbance.noise_std_m > 0 for s in flights) == 2
    here = run_episodes(flights, TrapEscape.wrap(HeldController.wrap(OnnxController.load(smoke.out / "expert.onnx"))),
                        seed=generalise.SEED, path_ratio=False).metrics
    row = saved["results"][0]["families"]["overhang"]["expert"]
    assert (row["goals"], row["collisions"], row["timeouts"]) == (
        int(here["reached"].sum()), int(here["collided"].sum()), int(here["timeout"].sum()))
    table = (tmp_path / "generalise.md").read_text()
    # the smoke run trains on passages (experiment/smoke.yaml), never on overhangs: only the overhangs are judged
    assert "| overhang | pass_under | yes | 4 |" in table and "| passage | thread_gap | no | 4 |" in table
    verdict = saved["never_trained_verdicts"]
    assert set(verdict) == {"overhang"} and verdict["overhang"]["expert"]["goals"] == row["goals"]
    trained = saved["results"][0]["families"]["overhang"]["controller"]
    met = trained["collisions"] <= row["collisions"] and trained["goals"] >= row["goals"]
    assert verdict["overhang"]["met"] == met
    assert [line.rstrip().endswith("| yes |" if met else "| **no** |") for line in table.splitlines()
            if line.startswith("| overhang |")] == [True]
    assert [line.rstrip().endswith("|  |") for line in table.splitlines() if line.startswith("| passage |")] == [True]


def test_the_generalisation_bench_refuses_an_unknown_family_and_a_folder_that_is_no_run(tmp_path, capsys):
    from fnn_torch.bench import generalise

    with pytest.raises(SystemExit):
        generalise.main([str(tmp_path), "--families", "tunnel"])
    assert "unknown families ['tunnel']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        generalise.main([str(tmp_path)])
    assert "not a train.py run (missing" in capsys.readouterr().err
