"""Tests for fnn_torch.sim.sonar: beam layout, hand-placed walls, cones, faults, mirror symmetry, eq. (1)."""

import math

import numpy as np
import pytest

from fnn_torch.sim.scenarios import clutter, seabed_ridge
from fnn_torch.sim.sonar import (
    SONAR_NAMES,
    Shape,
    SonarConfig,
    apply_faults,
    beam_directions,
    body_axes,
    plane_shape,
    read_sonars,
)
from fnn_torch.sim.world import Box, Environment, Seabed, Sphere, World

C30, S30 = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
CFG = SonarConfig()


def world(*obstacles, seabed=None):
    return World.single(Environment(tuple(obstacles), seabed))


def read(w, pos=(0.0, 0.0, 0.0), heading_deg=0.0, pitch_deg=0.0, cfg=CFG, rng=None):
    sonar, alt = read_sonars(w, 0, np.array([pos], float), np.array([math.radians(heading_deg)]),
                             np.array([math.radians(pitch_deg)]), cfg, rng)
    return sonar[0], float(alt[0])


# ---- layout ------------------------------------------------------------------------------------------------


def test_beam_directions_at_heading_zero():
    d = beam_directions(np.array([0.0]), np.array([0.0]), 30.0)[0]
    assert d.shape == (6, 3)
    assert d[0] == pytest.approx([C30, S30, 0.0])  # S1 front-left: +30 deg towards +y
    assert d[1] == pytest.approx([C30, -S30, 0.0])  # S2 front-right
    assert d[2] == pytest.approx([1.0, 0.0, 0.0])  # S3 forward
    assert d[3] == pytest.approx([C30, 0.0, S30])  # S4 forward-up
    assert d[4] == pytest.approx([C30, 0.0, -S30])  # S5 forward-down
    assert d[5] == pytest.approx([0.0, 0.0, -1.0])  # altimeter straight down
    assert SONAR_NAMES == ("S1", "S2", "S3", "S4", "S5")


def test_beam_directions_turn_and_pitch_with_the_body():
    d = beam_directions(np.array([math.pi / 2]), np.array([0.0]), 30.0)[0]
    assert d[0] == pytest.approx([-S30, C30, 0.0], abs=1e-12)  # heading +y: left is -x
    assert d[1] == pytest.approx([S30, C30, 0.0], abs=1e-12)
    p = math.radians(20.0)
    d = beam_directions(np.array([0.0]), np.array([p]), 30.0)[0]
    assert d[2] == pytest.approx([math.cos(p), 0.0, math.sin(p)])
    assert d[3] == pytest.approx([math.cos(p + math.radians(30)), 0.0, math.sin(p + math.radians(30))])
    assert d[4] == pytest.approx([math.cos(p - math.radians(30)), 0.0, math.sin(p - math.radians(30))])
    assert d[5] == pytest.approx([math.sin(p), 0.0, -math.cos(p)])  # the body's down axis


def test_body_axes_orthonormal_right_handed():
    rng = np.random.default_rng(0)
    h, p = rng.uniform(-math.pi, math.pi, 20), rng.uniform(-1.0, 1.0, 20)
    f, left, up = body_axes(h, p)
    for a in (f, left, up):
        assert np.linalg.norm(a, axis=1) == pytest.approx(np.ones(20))
    assert np.einsum("ij,ij->i", f, left) == pytest.approx(np.zeros(20), abs=1e-12)
    assert np.einsum("ij,ij->i", f, up) == pytest.approx(np.zeros(20), abs=1e-12)
    assert np.cross(f, left) == pytest.approx(up, abs=1e-12)
    d = beam_directions(h, p, 25.0)
    assert np.linalg.norm(d, axis=2) == pytest.approx(np.ones((20, 6)))
    # each side beam is 25 deg off the forward beam
    assert np.einsum("nkj,nj->nk", d[:, [0, 1, 3, 4]], f) == pytest.approx(np.full((20, 4), math.cos(math.radians(25))))


# ---- readings against hand-placed geometry -----------------------------------------------------------------


def test_wall_square_across_the_course():
    s, alt = read(world(Box((40.0, -100.0, -100.0), (45.0, 100.0, 100.0))))
    assert s == pytest.approx([40.0 / C30, 40.0 / C30, 40.0, 40.0 / C30, 40.0 / C30])
    assert alt == CFG.altimeter_range_m  # no seabed: no echo


def test_no_echo_reads_range():
    s, alt = read(world())
    assert s.tolist() == [50.0] * 5
    assert alt == 100.0
    # an obstacle beyond D reads D as well
    s, _ = read(world(Box((60.0, -100.0, -100.0), (65.0, 100.0, 100.0))))
    assert s.tolist() == [50.0] * 5
    s, _ = read(world(Box((60.0, -100.0, -100.0), (65.0, 100.0, 100.0))), cfg=SonarConfig(range_m=80.0))
    assert s[2] == pytest.approx(60.0)


def test_up_down_sonars_and_altimeter():
    w = world(Box((-100.0, -100.0, 20.0), (100.0, 100.0, 30.0)), seabed=Seabed.flat(-20.0))
    s, alt = read(w)
    assert s[3] == pytest.approx(20.0 / S30)  # S4 meets the ceiling
    assert s[4] == pytest.approx(20.0 / S30)  # S5 meets the seabed
    assert s[[0, 1, 2]].tolist() == [50.0, 50.0, 50.0]
    assert alt == pytest.approx(20.0)
    # pitched down 30 deg, S5 looks 60 deg down and S3 30 deg down; the altimeter tilts forward
    s, alt = read(w, pitch_deg=-30.0)
    assert s[4] == pytest.approx(20.0 / math.sin(math.radians(60.0)))
    assert s[2] == pytest.approx(40.0)
    assert alt == pytest.approx(20.0 / C30)


def test_left_obstacle_seen_by_s1_only():
    w = world(Sphere((30.0 * C30, 30.0 * S30, 0.0), 2.0))
    s, _ = read(w)
    assert s[0] == pytest.approx(28.0)
    assert s[1:].tolist() == [50.0] * 4
    # turning the vehicle to face it brings it to S3
    s, _ = read(w, heading_deg=30.0)
    assert s[2] == pytest.approx(28.0)


def test_batched_readings_match_single_and_respect_env():
    w = World.from_environments([Environment((Box((40.0, -100.0, -100.0), (45.0, 100.0, 100.0)),)), Environment()])
    sonar, alt = read_sonars(w, np.array([0, 1, 0]), np.zeros((3, 3)), np.array([0.0, 0.0, math.pi]),
                             np.zeros(3), CFG)
    assert sonar.shape == (3, 5) and alt.shape == (3,)
    assert sonar[0, 2] == pytest.approx(40.0)
    assert sonar[1].tolist() == [50.0] * 5  # env 1 is open water
    assert sonar[2].tolist() == [50.0] * 5  # facing away from the wall


def test_readings_with_the_clearance_are_the_readings_and_world_clearance():
    """``clearance=True`` adds each vehicle's ``World.clearance`` (one vehicle inside a solid, one over a seabed,
    one in open water), for a plain and a cone sonar; the readings are those of the call without it."""
    w = World.from_environments([
        Environment((Box((40.0, -100.0, -100.0), (45.0, 100.0, 100.0)), Sphere((0.0, 0.0, 0.0), 2.0))),
        Environment(seabed=Seabed.flat(-30.0)), Environment()])
    env, pos = np.array([0, 0, 1, 2]), np.array([[10.0, 0, 0], [0.5, 0, 0], [0, 0, 0], [0, 0, 0]])
    heading, pitch = np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 0.2, -0.3, 0.0])
    for cfg in (CFG, SonarConfig(cone_half_angle_deg=6.0, cone_rays=7)):
        sonar, alt, clear = read_sonars(w, env, pos, heading, pitch, cfg, clearance=True)
        plain = read_sonars(w, env, pos, heading, pitch, cfg)
        assert np.array_equal(sonar, plain[0]) and np.array_equal(alt, plain[1])
        assert np.array_equal(clear, w.clearance(env, pos))
        assert clear[0] == pytest.approx(8.0) and clear[1] < 0 and clear[2] == pytest.approx(30.0)
        assert np.isinf(clear[3])


# ---- cones -------------------------------------------------------------------------------------------------


CONE = SonarConfig(cone_half_angle_deg=10.0, cone_rays=9)


def test_cone_sees_an_object_the_axis_misses():
    a = math.radians(10.0)
    w = world(Sphere((30.0 * math.cos(a), 30.0 * math.sin(a), 0.0), 1.5))  # on a rim ray, 5.2 m off the axis
    single, _ = read(w)
    cone, _ = read(w, cfg=CONE)
    assert single[2] == 50.0
    assert cone[2] == pytest.approx(28.5)


def test_cone_square_wall_reads_axis_range():
    s, _ = read(world(Box((40.0, -100.0, -100.0), (45.0, 100.0, 100.0))), cfg=CONE)
    assert s[2] == pytest.approx(40.0)  # the axis is the shortest ray to a square face
    # the side beams' nearest rim ray is 20 deg off the wall normal
    assert s[0] == pytest.approx(40.0 / math.cos(math.radians(20.0)), rel=1e-3)


def test_cone_reading_is_min_over_rays_and_never_above_single_ray():
    env = clutter(5).env
    w = World.single(env)
    rng = np.random.default_rng(1)
    n = 200
    pos = np.column_stack([rng.uniform(100, 300, n), rng.uniform(180, 320, n), rng.uniform(190, 210, n)])
    h, p = rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.5, 0.5, n)
    ok = w.clearance(0, pos) > 0
    pos, h, p = pos[ok], h[ok], p[ok]
    single, _ = read_sonars(w, np.zeros(len(pos), int), pos, h, p, CFG)
    cone, _ = read_sonars(w, np.zeros(len(pos), int), pos, h, p, CONE)
    assert np.all(cone <= single + 1e-9)
    assert np.any(cone < single - 1.0)  # the cone does see more
    # wider cones see at least as much
    wide, _ = read_sonars(w, np.zeros(len(pos), int), pos, h, p, SonarConfig(cone_half_angle_deg=10.0,
                                                                             cone_rays=17))
    assert np.all(wide <= cone + 1e-9)


# ---- faults ------------------------------------------------------------------------------------------------


BIG = 200_000


def test_dropout_rate_reads_exactly_d():
    rng = np.random.default_rng(0)
    base = np.full((BIG // 5, 5), 25.0)
    out = apply_faults(base, 50.0, rng, dropout_prob=0.1)
    assert np.mean(out == 50.0) == pytest.approx(0.1, abs=0.005)
    assert set(np.unique(out).tolist()) == {25.0, 50.0}


def test_noise_std_and_mean():
    rng = np.random.default_rng(1)
    out = apply_faults(np.full((BIG // 5, 5), 25.0), 50.0, rng, noise_std_m=2.0)
    assert out.std() == pytest.approx(2.0, rel=0.02)
    assert out.mean() == pytest.approx(25.0, abs=0.03)


def test_noise_clipped_to_zero_and_d():
    rng = np.random.default_rng(2)
    out = apply_faults(np.array([[0.5, 49.5, 25.0, 25.0, 25.0]] * 2000), 50.0, rng, noise_std_m=5.0)
    assert out.min() >= 0.0 and out.max() <= 50.0
    assert np.any(out == 0.0) and np.any(out == 50.0)


def test_noise_on_echoes_only_leaves_no_echo_at_d_and_draws_the_same():
    """By default a beam that reads D (no echo) keeps D under any noise; ``noise_without_echo=True`` moves it
    too, an echo gets the same noise either way, and the other faults fall on the same readings (the same
    draws)."""
    base = np.tile([50.0, 12.0, 50.0, 30.0, 49.0], (2000, 1))
    kw = {"noise_std_m": 2.0, "dropout_prob": 0.1, "spurious_prob": 0.05}
    every = apply_faults(base, 50.0, np.random.default_rng(7), **kw, noise_without_echo=True)
    echoes = apply_faults(base, 50.0, np.random.default_rng(7), **kw)
    assert not SonarConfig().noise_without_echo
    no_echo = base == 50.0
    assert ((every[no_echo] > 20.0) & (every[no_echo] < 50.0)).mean() > 0.4  # D - |noise|
    open_water = echoes[no_echo]  # only a spurious echo (<= 20 m) takes it below D
    assert np.all((open_water == 50.0) | (open_water <= 20.0))
    assert np.array_equal(every[~no_echo], echoes[~no_echo])
    with pytest.raises(ValueError, match="noise_without_echo must be true or false"):
        SonarConfig(noise_without_echo="no")


def test_spurious_echoes_are_short_and_at_the_right_rate():
    rng = np.random.default_rng(3)
    out = apply_faults(np.full((BIG // 5, 5), 50.0), 50.0, rng, spurious_prob=0.2, spurious_max_m=20.0)
    short = out < 50.0
    assert short.mean() == pytest.approx(0.2, abs=0.005)
    assert out[short].max() <= 20.0
    assert out[short].mean() == pytest.approx(10.0, abs=0.1)  # uniform in [0, 20]
    # a spurious echo never lengthens a real one
    near = apply_faults(np.full((1000, 5), 5.0), 50.0, np.random.default_rng(4), spurious_prob=1.0)
    assert near.max() <= 5.0


def test_fault_parameters_per_vehicle():
    rng = np.random.default_rng(5)
    out = apply_faults(np.full((4, 5), 25.0), 50.0, rng, noise_std_m=[0.0, 1.0, 0.0, 0.0],
                       dropout_prob=[0.0, 0.0, 1.0, 0.0], spurious_prob=[0.0, 0.0, 0.0, 1.0])
    assert out[0].tolist() == [25.0] * 5
    assert np.all(out[1] != 25.0)
    assert out[2].tolist() == [50.0] * 5
    assert np.all(out[3] <= 20.0)


def test_noisy_readings_seeded():
    cfg = SonarConfig(noise_std_m=1.0, dropout_prob=0.1, spurious_prob=0.05)
    assert cfg.noisy and not CFG.noisy
    w = world(Box((30.0, -100.0, -100.0), (35.0, 100.0, 100.0)))
    pos = np.zeros((50, 3))
    args = (w, np.zeros(50, int), pos, np.zeros(50), np.zeros(50), cfg)
    a, _ = read_sonars(*args, np.random.default_rng(7))
    b, _ = read_sonars(*args, np.random.default_rng(7))
    c, _ = read_sonars(*args, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError, match="random generator is required"):
        read_sonars(*args)


# ---- mirror symmetry ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("env", [clutter(2).env, clutter(6).env, seabed_ridge("free").env], ids=["c2", "c6", "seabed"])
def test_mirroring_the_world_swaps_s1_s2(env):
    y0 = 250.0
    w, wm = World.single(env), World.single(env.mirrored_y(y0))
    rng = np.random.default_rng(11)
    n = 300
    pos = np.column_stack([rng.uniform(100, 400, n), rng.uniform(150, 350, n), rng.uniform(190, 230, n)])
    h, p = rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.5, 0.5, n)
    mpos = pos * [1, -1, 1] + [0, 2 * y0, 0]
    e = np.zeros(n, int)
    s, alt = read_sonars(w, e, pos, h, p, CONE)
    sm, altm = read_sonars(wm, e, mpos, -h, p, CONE)
    assert sm[:, 0] == pytest.approx(s[:, 1], abs=1e-6)
    assert sm[:, 1] == pytest.approx(s[:, 0], abs=1e-6)
    assert sm[:, 2:] == pytest.approx(s[:, 2:], abs=1e-6)
    assert altm == pytest.approx(alt, abs=1e-6)
    assert np.mean(s < 50.0) > 0.05  # the poses do see something


# ---- eq. (1) plane shape -----------------------------------------------------------------------------------


def test_plane_shape_hand_numbers():
    d = 40.0 / C30
    shape, slope = plane_shape(d, 40.0, d)
    assert shape == Shape.PLANAR and slope == pytest.approx(0.0, abs=1e-9)
    # eq. (1) with the centre sonar d0 ahead of the side sonars: d_side cos(theta) = d_centre + d0
    shape, _ = plane_shape(d, 38.0, d, d0=2.0)
    assert shape == Shape.PLANAR
    assert plane_shape(d, 30.0, d)[0] == Shape.CONVEX  # the centre stands out
    assert plane_shape(d, 48.0, d)[0] == Shape.CONCAVE  # the centre recedes
    assert plane_shape(d, 44.0, 50.0)[0] == Shape.PARTIAL  # one side, not square with the centre
    assert plane_shape(50.0, 36.0, d)[0] == Shape.PARTIAL
    assert plane_shape(50.0, 40.0, 50.0)[0] == Shape.NONE
    assert plane_shape(50.0, 50.0, 50.0)[0] == Shape.NONE
    assert np.isnan(plane_shape(d, 30.0, d)[1])


def test_plane_shape_the_papers_case():
    # Section 2.2: front-left (d2) and forward (d1) echoes with d2 cos(theta) = d1 + d0 and no right echo
    # "is considered a planar obstacle to the front-left". theta = 30 deg, d1 = 20 m, d0 = 1 m:
    # d2 = 21 / cos 30 = 24.249 m.
    d2 = 21.0 / C30
    shape, slope = plane_shape(d2, 20.0, 50.0, d0=1.0)
    assert shape == Shape.PLANAR and slope == 0.0
    assert plane_shape(50.0, 20.0, d2, d0=1.0)[0] == Shape.PLANAR  # the mirror case, front-right
    assert plane_shape(d2 + 1.0 / C30, 20.0, 50.0, d0=1.0)[0] == Shape.PARTIAL  # 1 m off eq. (1): no claim


def test_plane_shape_slope_hand_numbers():
    # a face through (30, 0) receding 20 deg towards side a: r = 30 / (cos(b) -+ sin(b) tan 20)
    t = math.tan(math.radians(20.0))
    da, db = 30.0 / (C30 - S30 * t), 30.0 / (C30 + S30 * t)
    shape, slope = plane_shape(da, 30.0, db)
    assert shape == Shape.SLOPE
    assert slope == pytest.approx(20.0)
    shape, slope = plane_shape(db, 30.0, da)
    assert shape == Shape.SLOPE and slope == pytest.approx(-20.0)


def test_plane_shape_tolerance():
    d = 40.0 / C30
    assert plane_shape(d + 0.3 / C30, 40.0, d)[0] == Shape.PLANAR  # within tol = 0.5 m
    assert plane_shape(d, 40.0 + 0.4, d)[0] == Shape.PLANAR
    assert plane_shape(d, 40.0 + 0.6, d)[0] == Shape.CONCAVE
    assert plane_shape(d, 40.0 + 0.6, d, tol=1.0)[0] == Shape.PLANAR


def test_plane_shape_broadcasts():
    d = 40.0 / C30
    shape, slope = plane_shape(np.array([d, d, 50.0, 50.0]), np.array([40.0, 30.0, 40.0, 45.0]), d)
    assert shape.tolist() == [Shape.PLANAR, Shape.CONVEX, Shape.PLANAR, Shape.PARTIAL]
    assert slope.shape == (4,)


def shape_from_geometry(w, heading_deg, pos=(0.0, 0.0, 0.0)):
    s, _ = read(w, pos=pos, heading_deg=heading_deg)
    return plane_shape(s[0], s[2], s[1]), s


def test_plane_shape_from_a_square_wall():
    (shape, slope), s = shape_from_geometry(world(Box((30.0, -100.0, -100.0), (35.0, 100.0, 100.0))), 0.0)
    assert s[0] * C30 == pytest.approx(s[2])  # eq. (1) holds on the actual readings
    assert shape == Shape.PLANAR and slope == pytest.approx(0.0, abs=1e-9)


def test_plane_shape_from_an_oblique_wall():
    # turning the nose 10 deg right makes the square wall oblique; it recedes towards the right (side b)
    (shape, slope), s = shape_from_geometry(world(Box((30.0, -100.0, -100.0), (35.0, 100.0, 100.0))), -10.0)
    assert s[1] > s[0]
    assert shape == Shape.SLOPE
    assert slope == pytest.approx(-10.0)


def test_plane_shape_from_an_inside_corner():
    # an L of two walls, inner corner at (30, 30); looking into it at heading 45 deg
    w = world(Box((30.0, -50.0, -50.0), (31.0, 31.0, 50.0)), Box((-50.0, 30.0, -50.0), (31.0, 31.0, 50.0)))
    (shape, _), s = shape_from_geometry(w, 45.0)
    assert s[2] == pytest.approx(30.0 * math.sqrt(2.0))
    assert s[0] == pytest.approx(30.0 / math.cos(math.radians(15.0)))
    assert shape == Shape.CONCAVE


def test_plane_shape_from_a_corner_pointing_at_the_vehicle():
    c = 15.0 / math.sqrt(2.0)  # the box corner 15 m ahead along heading 45 deg
    (shape, _), s = shape_from_geometry(world(Box((c, c, -50.0), (80.0, 80.0, 50.0))), 45.0)
    assert s[2] == pytest.approx(15.0)
    assert s[0] == pytest.approx(15.0 / (C30 - S30))  # the faces recede at 45 deg
    assert shape == Shape.CONVEX


def test_plane_shape_from_a_wall_on_one_side_and_open_water():
    # the paper's case from geometry: a square wall ahead and to the left, open water on the right
    wall = world(Box((30.0, -15.0, -100.0), (35.0, 100.0, 100.0)))
    (shape, _), s = shape_from_geometry(wall, 0.0)
    assert s[1] == 50.0 and s[0] < 50.0
    assert shape == Shape.PLANAR
    (shape, _), s = shape_from_geometry(wall, -10.0)  # the same wall, oblique: two echoes cannot tell more
    assert s[1] == 50.0 and s[0] < 50.0
    assert shape == Shape.PARTIAL
    (shape, _), _ = shape_from_geometry(world(), 0.0)
    assert shape == Shape.NONE


def test_plane_shape_in_the_vertical_plane():
    # S4 / S3 / S5 against a wall: the vertical triple is planar too
    s, _ = read(world(Box((30.0, -100.0, -100.0), (35.0, 100.0, 100.0))))
    assert plane_shape(s[3], s[2], s[4])[0] == Shape.PLANAR


# ---- config validation -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("field", "value", "match"), [
    ("range_m", 0.0, "range_m must be a finite number > 0"),
    ("altimeter_range_m", np.inf, "altimeter_range_m"),
    ("side_angle_deg", 90.0, r"side_angle_deg must be in \(0, 90\)"),
    ("cone_half_angle_deg", -1.0, "cone_half_angle_deg"),
    ("cone_rays", 2.5, r"SonarConfig\.cone_rays must be an int >= 1, got 2\.5"),
    ("cone_rays", 0, r"SonarConfig\.cone_rays must be an int >= 1, got 0"),
    ("noise_std_m", -0.1, r"SonarConfig\.noise_std_m must be a finite number >= 0, got -0\.1"),
    ("dropout_prob", 1.5, "dropout_prob must be a probability"),
    ("spurious_prob", -0.1, "spurious_prob must be a probability"),
])
def test_sonar_config_validation(field, value, match):
    with pytest.raises(ValueError, match=match):
        SonarConfig(**{field: value})
