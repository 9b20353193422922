"""Tests for fnn_torch.sim.scenarios: builders, the suite, disturbances, mirroring, make_scenarios, clutter seeds."""

import math
from pathlib import Path

import numpy as np
import pytest

from fnn_torch.sim.scenarios import (
    GOAL,
    PAPER_BOX,
    SCENARIOS,
    STANDARD_DISTURBANCE,
    STANDARD_DISTURBANCE_VERTICAL,
    START,
    Disturbance,
    Scenario,
    clutter,
    corridor,
    dead_end,
    edge_set,
    make_scenarios,
    open_water,
    paper,
    seabed_ridge,
    single_obstacle,
    sphere,
    suite,
    tall_face,
    trap_set,
    u_trap,
    validation_set,
    wall,
    wall_gap,
)
from fnn_torch.sim.vehicle import PLANES
from fnn_torch.sim.world import Environment, World

SUITE = suite()
BUILT = [paper(p) for p in PLANES] + [
    single_obstacle(-10.0), single_obstacle(15.0, 5.0), sphere("vertical"), sphere("horizontal"), wall(),
    wall_gap(), wall_gap(-30.0, 40.0), corridor(), corridor(4, -20.0, 40.0), u_trap(), clutter(0), clutter(99, 20),
    seabed_ridge("vertical"), seabed_ridge("free", 230.0), open_water("horizontal"), open_water("free"),
] + edge_set(disturbed=False)


def track_clearance(s: Scenario, n: int = 1001) -> np.ndarray:
    """True clearance along the straight segment start -> goal."""
    pts = np.linspace(s.start, s.goal, n)
    return World.single(s.env).clearance(0, pts)


CALM_SUITE = [s for s in SUITE if not s.disturbed]


def test_each_disturbed_suite_scenario_is_its_calm_twin_with_a_disturbance():
    """So the per-scenario tests below need only the calm half of the suite: the other half differs from it
    in the disturbance and the name, nothing else."""
    import dataclasses

    calm = {s.name: s for s in CALM_SUITE}
    disturbed = [s for s in SUITE if s.disturbed]
    assert len(disturbed) == len(calm)
    for s in disturbed:
        twin = calm[s.name.removesuffix("+disturbed")]
        assert s.disturbance.active and not twin.disturbance.active
        assert dataclasses.replace(s, name=twin.name, disturbance=twin.disturbance) == twin


@pytest.mark.parametrize("s", BUILT + CALM_SUITE, ids=lambda s: s.name)
def test_every_scenario_is_valid(s):
    assert isinstance(s.env, Environment)
    assert s.plane in PLANES
    lo, hi = np.array(s.bounds_lo), np.array(s.bounds_hi)
    assert np.all(lo < hi)
    for p in (s.start, s.goal):
        assert np.all(np.asarray(p) >= lo) and np.all(np.asarray(p) <= hi)
    w = World.single(s.env)
    clear = w.clearance(0, np.array([s.start, s.goal]))
    assert clear[0] > 10.0, "the start must be well clear of every obstacle"
    assert clear[1] > s.goal_tol_m, "the goal must be reachable"
    assert s.goal_tol_m > 0 and s.max_time_s > 0


@pytest.mark.parametrize("s", CALM_SUITE, ids=lambda s: s.name)
def test_suite_obstacles_block_the_straight_track(s):
    """Every suite scenario puts something on the line start -> goal (so avoidance is needed)."""
    assert track_clearance(s).min() < 1.0
    assert s.start == START and s.goal == GOAL
    assert s.heading_deg == 0.0 and s.pitch_deg == 0.0


def test_suite_names_unique_and_complete():
    names = [s.name for s in SUITE]
    assert len(names) == len(set(names))
    calm = [s for s in SUITE if not s.disturbed]
    disturbed = [s for s in SUITE if s.disturbed]
    assert len(calm) == len(disturbed) == len(SUITE) // 2
    assert {s.name + "+disturbed" for s in calm} == {s.name for s in disturbed}
    for kind in ("paper_horizontal", "paper_vertical", "paper_free", "wall", "wall_gap", "corridor", "u_trap",
                 "seabed_vertical", "clutter_7", "single_+10", "single_-10"):
        assert kind in names
    assert [s.name for s in SUITE if s.trap] == ["u_trap", "u_trap+disturbed"]


def test_suite_options():
    assert len(suite(clutter_seeds=2, disturbed=False, include_paper=False)) == 10 + 2
    assert not any(s.disturbed for s in suite(clutter_seeds=1, disturbed=False))
    assert not any(s.name.startswith("paper") for s in suite(clutter_seeds=1, include_paper=False))


def test_disturbed_variants_carry_the_standard_disturbance():
    calm = {s.name: s for s in SUITE if not s.disturbed}
    for s in SUITE:
        if s.disturbed:
            assert s.disturbance == (STANDARD_DISTURBANCE_VERTICAL if s.plane == "vertical" else STANDARD_DISTURBANCE)
            base = calm[s.name.removesuffix("+disturbed")]
            assert s.env == base.env and s.plane == base.plane and s.start == base.start
        else:
            assert s.disturbance == Disturbance()
    assert STANDARD_DISTURBANCE.noise_std_m == 1.0
    assert STANDARD_DISTURBANCE.dropout_prob == 0.1
    assert STANDARD_DISTURBANCE.current_mps == (0.0, 0.3, 0.0)


def test_paper_scenario_matches_section_4():
    for plane in PLANES:
        s = paper(plane)
        assert s.plane == plane and s.name == f"paper_{plane}"
        assert s.env.obstacles == (PAPER_BOX,)
    assert np.subtract(PAPER_BOX.hi, PAPER_BOX.lo).tolist() == [100.0, 300.0, 50.0]
    assert START == (0.0, 250.0, 200.0) and GOAL == (500.0, 250.0, 200.0)
    # the box is centred across the track
    assert (PAPER_BOX.lo[1] + PAPER_BOX.hi[1]) / 2 == START[1]


def test_single_obstacle_offset():
    s = single_obstacle(10.0, 20.0)
    (cyl,) = s.env.obstacles
    assert (cyl.x, cyl.y, cyl.radius) == (250.0, 260.0, 20.0)
    assert single_obstacle(-10.0).env.obstacles[0].y == 240.0


def test_wall_gap_geometry():
    s = wall_gap(20.0, 30.0)
    lo, hi = s.env.obstacles
    assert lo.hi[1] == pytest.approx(255.0) and hi.lo[1] == pytest.approx(285.0)
    w = World.single(s.env)
    # the centre of the gap is open, the track is blocked
    assert w.clearance(0, np.array([[245.0, 270.0, 200.0]]))[0] == pytest.approx(15.0)
    assert w.clearance(0, np.array([[245.0, 250.0, 200.0]]))[0] < 0


def test_corridor_funnel_never_widens_and_exits_off_track():
    s = corridor(6, 25.0, 30.0)
    boxes = s.env.obstacles
    left = [b for b in boxes if b.lo[1] > START[1]]
    right = [b for b in boxes if b.hi[1] < START[1] + 25.0 and b not in left]
    widths = [lft.lo[1] - rgt.hi[1] for lft, rgt in zip(left, right, strict=True)]
    assert widths == sorted(widths, reverse=True)
    assert widths[-1] == pytest.approx(30.0)
    assert (left[-1].lo[1] + right[-1].hi[1]) / 2 == pytest.approx(275.0)


def test_u_trap_is_open_towards_the_start():
    s = u_trap()
    w = World.single(s.env)
    # inside the U on the track is free, the bottom is behind it, the goal beyond
    assert w.clearance(0, np.array([[260.0, 250.0, 200.0]]))[0] > 30.0
    assert track_clearance(s).min() < 0
    assert s.trap


def test_seabed_ridge_crest_above_cruise_depth():
    s = seabed_ridge("vertical", 215.0)
    sb = s.env.seabed
    assert float(sb.height(250.0, 250.0)) == pytest.approx(215.0)
    assert float(sb.height(0.0, 250.0)) == pytest.approx(150.0, abs=1e-6)
    assert float(sb.height(250.0, 0.0)) == float(sb.height(250.0, 500.0))  # a ridge across the track
    assert s.plane == "vertical"


def test_clutter_is_seeded():
    a, b, c = clutter(3), clutter(3), clutter(4)
    assert a.env == b.env
    assert a.env != c.env
    assert len(clutter(3, 25).env.obstacles) == 25
    # the first obstacle sits on the track
    first = a.env.obstacles[0]
    assert World.single(Environment((first,))).clearance(0, np.linspace(START, GOAL, 501)).min() < 0


def test_clutter_seeds_all_differ():
    envs = [clutter(s).env for s in range(8)]
    assert len(set(envs)) == 8


@pytest.mark.parametrize("s", SUITE, ids=lambda s: s.name)
def test_starts_not_inside_obstacles(s):
    assert World.single(s.env).clearance(0, np.array([s.start]))[0] > 1.0


# ---- disturbance -------------------------------------------------------------------------------------------


def test_disturbance_current_at():
    d = Disturbance(current_mps=(0.1, 0.2, 0.0), current_swing_mps=0.5, current_period_s=400.0)
    assert d.current_at(0.0) == pytest.approx([0.6, 0.2, 0.0])
    assert d.current_at(100.0) == pytest.approx([0.1, 0.7, 0.0])
    assert d.current_at(200.0) == pytest.approx([-0.4, 0.2, 0.0])
    assert d.current_at(400.0) == pytest.approx(d.current_at(0.0))
    assert d.active and not Disturbance().active
    assert Disturbance(noise_std_m=0.5).active and Disturbance(current_swing_mps=0.1).active


@pytest.mark.parametrize(("kw", "match"), [
    ({"noise_std_m": -1.0}, r"Disturbance\.noise_std_m must be a finite number >= 0, got -1\.0"),
    ({"dropout_prob": 1.1}, r"Disturbance\.dropout_prob must be a probability in \[0, 1\], got 1\.1"),
    ({"spurious_prob": -0.5}, r"Disturbance\.spurious_prob must be a probability in \[0, 1\], got -0\.5"),
    ({"current_period_s": 0.0}, r"Disturbance\.current_period_s must be a finite number > 0, got 0\.0"),
    ({"current_swing_mps": float("nan")}, r"Disturbance\.current_swing_mps must be a finite number, got nan"),
])
def test_disturbance_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        Disturbance(**kw)


# ---- mirroring ---------------------------------------------------------------------------------------------


def test_mirrored_scenario_mirrors_start_goal_current_and_world():
    s = Scenario(name="x", env=single_obstacle(30.0).env, start=(0.0, 250.0, 200.0), goal=(500.0, 300.0, 210.0),
                 heading_deg=15.0, pitch_deg=5.0,
                 disturbance=Disturbance(noise_std_m=1.0, current_mps=(0.1, 0.3, -0.05)))
    m = s.mirrored()
    assert m.name == "x+mirrored"
    assert m.start == (0.0, 250.0, 200.0)
    assert m.goal == (500.0, 200.0, 210.0)
    assert m.heading_deg == -15.0 and m.pitch_deg == 5.0
    assert m.disturbance.current_mps == (0.1, -0.3, -0.05)
    assert m.disturbance.noise_std_m == 1.0
    assert m.env.obstacles[0].y == pytest.approx(220.0)
    assert m.bounds_lo[1] <= m.bounds_hi[1]
    assert m.bounds_lo[1] == pytest.approx(0.0) and m.bounds_hi[1] == pytest.approx(500.0)
    # mirroring twice is the identity (up to the name)
    mm = m.mirrored()
    assert mm.env == s.env and mm.goal == s.goal and mm.disturbance == s.disturbance


def test_mirrored_clearance_is_mirrored():
    s = clutter(1)
    m = s.mirrored()
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0, 500, 500), rng.uniform(100, 400, 500), rng.uniform(150, 250, 500)])
    mpts = pts * [1, -1, 1] + [0, 500, 0]
    assert World.single(m.env).clearance(0, mpts) == pytest.approx(World.single(s.env).clearance(0, pts))


def test_mirrored_swinging_current():
    s = open_water().with_disturbance(Disturbance(current_swing_mps=0.2, current_period_s=100.0))
    m = s.mirrored()
    t = 25.0  # a quarter period: the swing points along +y
    assert m.disturbance.current_at(t) == pytest.approx(s.disturbance.current_at(t) * [1, -1, 1])


EDGE = edge_set()


def test_edge_set_names_and_twins():
    names = [s.name for s in EDGE]
    calm = ["tall_face", "wide_box", "double_vertical", "double_horizontal", "dead_end", "u_trap"]
    assert names == calm + [n + "+disturbed" for n in calm]
    assert [s.name for s in EDGE if s.trap] == ["dead_end", "u_trap", "dead_end+disturbed", "u_trap+disturbed"]
    assert make_scenarios("edge") == EDGE
    assert not {n for n in names} & {s.name for s in SUITE} - {"u_trap", "u_trap+disturbed"}


TRAPS = trap_set()


def test_the_held_out_traps_are_no_other_set_s_and_fly_calm_and_in_three_currents():
    names = [s.name for s in TRAPS]
    assert len(TRAPS) == 64 and len(set(names)) == 64 and all(s.trap for s in TRAPS)
    assert not set(names) & {s.name for s in [*SUITE, *EDGE, *validation_set()]}
    calm = [s for s in TRAPS if not s.disturbed]
    assert len(calm) == 16
    currents = sorted(s.disturbance.current_mps[1] for s in TRAPS if s.disturbed)
    assert currents == sorted([0.2, -0.3, 0.4] * 16)
    assert {s.disturbance.noise_std_m for s in TRAPS if s.disturbed} == {STANDARD_DISTURBANCE.noise_std_m}
    assert make_scenarios("traps") == TRAPS


@pytest.mark.parametrize("s", [s for s in TRAPS if not s.disturbed], ids=lambda s: s.name)
def test_each_held_out_trap_is_open_towards_the_start_and_closed_on_the_track(s):
    w = World.single(s.env)
    (end,) = [b for b in s.env.obstacles if b.lo[0] == 300.0]  # what closes it, across the track
    inside = 290.0, (end.lo[1] + end.hi[1]) / 2
    assert w.clearance(0, np.array([[*inside, 200.0]]))[0] > 8.0  # inside, 10 m in front of the closed end
    assert w.clearance(0, np.array([[START[0], inside[1], 200.0]]))[0] > 100.0  # the way in is open
    assert track_clearance(s).min() < 0


def test_the_trap_builders_keep_the_edge_set_s_geometry_by_default():
    assert u_trap().name == "u_trap" and dead_end().name == "dead_end"
    assert [(b.lo, b.hi) for b in dead_end().env.obstacles] == [
        ((150.0, 220.0, 120.0), (310.0, 225.0, 280.0)), ((150.0, 275.0, 120.0), (310.0, 280.0, 280.0)),
        ((300.0, 220.0, 120.0), (310.0, 280.0, 280.0))]
    assert [(b.lo, b.hi) for b in u_trap().env.obstacles] == [
        ((300.0, 190.0, 120.0), (310.0, 310.0, 280.0)), ((220.0, 190.0, 120.0), (310.0, 200.0, 280.0)),
        ((220.0, 300.0, 120.0), (310.0, 310.0, 280.0))]
    assert u_trap(70.0, 60.0, -12.0).name == "u_trap_70x60-12"


@pytest.mark.parametrize("s", edge_set(disturbed=False), ids=lambda s: s.name)
def test_edge_obstacles_block_the_straight_track(s):
    assert track_clearance(s).min() < 1.0
    assert s.start == START and s.goal == GOAL


def test_the_tall_face_cannot_be_climbed_within_the_sonar_range():
    """Seen at the 50 m range and climbed at the 30 deg pitch limit at once, the vehicle gains 50 tan 30 =
    28.9 m before the face, less than its 40 m; and the face reaches 80 m below the cruise depth."""
    (face,) = tall_face().env.obstacles
    assert face.hi[2] - START[2] > 50.0 * math.tan(math.radians(30.0)) + 10.0
    assert START[2] - face.lo[2] > 50.0
    assert tall_face().plane == "vertical"


# ---- make_scenarios ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "params", "names"), [
    ("paper_horizontal", {}, ["paper_horizontal"]),
    ("paper_vertical", {}, ["paper_vertical"]),
    ("paper_free", {}, ["paper_free"]),
    ("paper_horizontal", {"plane": "free"}, ["paper_free"]),
    ("paper_disturbed", {}, ["paper_horizontal+disturbed"]),
    ("single", {"offset_m": -10.0}, ["single_-10"]),
    ("sphere", {}, ["sphere_vertical"]),
    ("wall", {}, ["wall"]),
    ("wall_gap", {"gap_centre_m": 0.0}, ["wall_gap"]),
    ("corridor", {"n_steps": 3}, ["corridor"]),
    ("u_trap", {}, ["u_trap"]),
    ("clutter", {"seeds": [1, 2, 5]}, ["clutter_1", "clutter_2", "clutter_5"]),
    ("clutter", {}, [f"clutter_{k}" for k in range(8)]),
    ("seabed", {"plane": "free"}, ["seabed_free"]),
    ("open", {}, ["open_horizontal"]),
])
def test_make_scenarios_builders(name, params, names):
    assert [s.name for s in make_scenarios(name, **params)] == names


def test_make_scenarios_suite_equals_suite():
    assert make_scenarios("suite", clutter_seeds=2) == suite(clutter_seeds=2)


def test_make_scenarios_applies_a_disturbance():
    (s,) = make_scenarios("wall", disturbance={"noise_std_m": 2.0, "current_mps": [0.0, -0.1, 0.0]})
    assert s.name == "wall+disturbed"
    assert s.disturbance == Disturbance(noise_std_m=2.0, current_mps=(0.0, -0.1, 0.0))
    (s,) = make_scenarios("wall", disturbance=STANDARD_DISTURBANCE)
    assert s.disturbance == STANDARD_DISTURBANCE
    (s,) = make_scenarios("wall", disturbance={})
    assert not s.disturbed


def test_make_scenarios_errors():
    with pytest.raises(ValueError, match=r"unknown scenario 'nope'; expected one of \[.*'paper_vertical'.*\]"):
        make_scenarios("nope")
    with pytest.raises(ValueError, match="unknown scenario 'paper'"):  # a builder, not a name of the vocabulary
        make_scenarios("paper")
    with pytest.raises(ValueError, match="scenario 'wall': bad parameters"):
        make_scenarios("wall", height=3.0)
    with pytest.raises(ValueError, match="scenario 'paper_free': bad parameters"):
        make_scenarios("paper_free", planes="free")
    with pytest.raises(ValueError, match="plane must be one of"):
        make_scenarios("paper_horizontal", plane="diagonal")
    with pytest.raises(ValueError, match="radius must be > 0"):
        make_scenarios("single", radius_m=-1.0)


def test_paper_disturbed_is_the_standard_disturbance_and_can_be_calmed():
    (s,) = make_scenarios("paper_disturbed")
    assert s.disturbance == STANDARD_DISTURBANCE
    (s,) = make_scenarios("paper_disturbed", disturbance={})
    assert not s.disturbed and s.name == "paper_horizontal"


def test_the_hydra_scenario_group_is_the_vocabulary():
    """configs/scenario/<name>.yaml exists for every name of SCENARIOS, and names itself."""
    import yaml

    folder = Path(__file__).resolve().parents[1] / "configs" / "scenario"
    files = {p.stem: yaml.safe_load(p.read_text()) for p in folder.glob("*.yaml")}
    assert set(files) == set(SCENARIOS)
    assert all(cfg == {"name": stem} for stem, cfg in files.items())


def test_make_scenarios_bad_disturbance_key_is_a_value_error():
    with pytest.raises(ValueError, match="noise"):
        make_scenarios("wall", disturbance={"noise": 1.0})


@pytest.mark.parametrize("kw", [{"noise_std_m": math.nan}, {"current_mps": (0.3, 0.0)},
                                {"current_mps": (0.0, math.inf, 0.0)}, {"current_swing_mps": math.nan}],
                         ids=["nan-noise", "2d-current", "inf-current", "nan-swing"])
def test_disturbance_rejects_malformed_values(kw):
    with pytest.raises(ValueError):
        Disturbance(**kw)


def test_scenario_validation():
    env = Environment()
    with pytest.raises(ValueError, match="plane must be one of"):
        Scenario(name="a", env=env, plane="up")
    with pytest.raises(ValueError, match="goal_tol_m and max_time_s must be > 0"):
        Scenario(name="a", env=env, goal_tol_m=0.0)
    with pytest.raises(ValueError, match="start must be 3 finite coordinates"):
        Scenario(name="a", env=env, start=(0.0, math.nan, 200.0))
    with pytest.raises(ValueError, match=r"goal .* lies outside the bounds"):
        Scenario(name="a", env=env, goal=(900.0, 250.0, 200.0))


def test_with_disturbance_keeps_geometry():
    s = wall()
    d = s.with_disturbance()
    assert d.name == "wall+disturbed" and d.disturbed and not s.disturbed
    assert d.env is s.env
    assert s.with_disturbance(Disturbance(dropout_prob=0.2), suffix="+drop").name == "wall+drop"


def test_the_validation_set_shares_no_scenario_seed_or_geometry_with_the_suite():
    """Selection is judged on worlds the evaluation never flies: no environment (obstacles and seabed) and no
    clutter seed in common, calm or disturbed. (Builder names repeat: a corridor of the validation set has
    another exit than the suite's.)"""
    from fnn_torch.sim.scenarios import validation_set

    val, ev = validation_set(), suite()
    assert not {s.env for s in val} & {s.env for s in ev}
    seeds = [{int(s.name.split("_")[1].split("+")[0]) for s in group if s.name.startswith("clutter_")}
             for group in (val, ev)]
    assert seeds[0] and seeds[1] and not seeds[0] & seeds[1]


def test_the_validation_set_has_obstacles_in_every_plane_the_suite_has():
    """Selection judges the networks in each plane the evaluation flies them in: every plane with an obstacle
    or a seabed in the suite has one in the validation set, the vertical plane's three named."""
    from fnn_torch.sim.scenarios import validation_set

    def planes(group):
        return {s.plane for s in group if s.env.obstacles or s.env.seabed is not None}

    assert planes(suite()) == {"horizontal", "vertical", "free"}
    assert planes(validation_set()) == planes(suite())
    vertical = [s.name for s in validation_set() if s.plane == "vertical"]
    assert {"block_vertical_230_60_+12", "sphere_vertical_20_-6", "seabed_vertical_210"} <= set(vertical)


def test_block_is_the_paper_box_shortened_and_lowered():
    from fnn_torch.sim.scenarios import PAPER_BOX, block

    (box,) = block("vertical", 230.0, 60.0, 12.0).env.obstacles
    assert box.lo == (230.0, PAPER_BOX.lo[1], PAPER_BOX.lo[2]) and box.hi == (290.0, PAPER_BOX.hi[1], 212.0)


def test_a_track_must_stay_in_the_plane_of_motion():
    import dataclasses

    with pytest.raises(ValueError, match=r"horizontal-plane track must keep z = 200\.0"):
        dataclasses.replace(open_water(), waypoints=((250.0, 300.0, 210.0),))
    with pytest.raises(ValueError, match=r"vertical-plane track must keep y = 250\.0"):
        dataclasses.replace(open_water("vertical"), waypoints=((250.0, 300.0, 210.0),))
    flipped = dataclasses.replace(open_water(), waypoints=((250.0, 300.0, 200.0),)).mirrored()
    assert flipped.waypoints == ((250.0, 200.0, 200.0),)
