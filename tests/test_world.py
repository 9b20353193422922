"""Tests for fnn_torch.sim.world: hand-computed ray casts and clearances, batching, mirroring, validation."""

import math

import numpy as np
import pytest

from fnn_torch.sim.world import Box, Cylinder, Environment, Seabed, Sphere, World

S2 = 1.0 / math.sqrt(2.0)


def cast(world, origin, direction, max_range=100.0, env=None):
    return float(world.ray_cast(env, np.array([origin], float), np.array([direction], float), max_range)[0])


def clear(world, point, env=None):
    return float(world.clearance(env, np.array([point], float))[0])


def one(*obstacles, seabed=None):
    return World.single(Environment(tuple(obstacles), seabed))


# ---- box --------------------------------------------------------------------------------------------------


BOX = Box((10, -1, -1), (12, 1, 1))


def test_box_axis_hit():
    assert cast(one(BOX), (0, 0, 0), (1, 0, 0)) == pytest.approx(10.0)


def test_box_diagonal_face_hit():
    w = one(Box((5, -10, -1), (8, 10, 1)))
    assert cast(w, (0, 0, 0), (S2, S2, 0)) == pytest.approx(5 * math.sqrt(2))


def test_box_parallel_ray():
    w = one(BOX)
    with np.errstate(all="raise"):
        assert cast(w, (0, 2, 0), (1, 0, 0)) == math.inf  # zero y, z components, outside the y slab
        assert cast(w, (0, 0.5, 0.5), (1, 0, 0)) == pytest.approx(10.0)
        assert cast(w, (0, 1, 0), (1, 0, 0)) == pytest.approx(10.0)  # grazing along the face y = hi


def test_box_origin_inside_and_range():
    w = one(BOX)
    assert cast(w, (11, 0, 0), (0, 0, 1)) == 0.0
    assert cast(w, (0, 0, 0), (1, 0, 0), max_range=5.0) == math.inf
    assert cast(w, (0, 0, 0), (1, 0, 0), max_range=10.0) == pytest.approx(10.0)
    assert cast(w, (0, 0, 0), (-1, 0, 0)) == math.inf  # box behind the ray


# ---- cylinder ---------------------------------------------------------------------------------------------


CYL = Cylinder(0, 0, 2, -5, 5)


def test_cylinder_side():
    w = one(CYL)
    assert cast(w, (10, 0, 0), (-1, 0, 0)) == pytest.approx(8.0)
    assert cast(w, (3, 4, 1), (-0.6, -0.8, 0)) == pytest.approx(3.0)  # 5 m from the axis, radius 2


def test_cylinder_over_top_misses():
    assert cast(one(CYL), (10, 0, 6), (-1, 0, 0)) == math.inf


def test_cylinder_cap_straight_down():
    w = one(CYL)
    assert cast(w, (0.5, 0, 9), (0, 0, -1)) == pytest.approx(4.0)
    assert cast(w, (0.5, 0, -9), (0, 0, 1)) == pytest.approx(4.0)
    assert cast(w, (2.5, 0, 9), (0, 0, -1)) == math.inf  # vertical ray beside the cylinder


def test_cylinder_cap_and_side_diagonal():
    # Going down at 45° towards +y from (0, -4.5, 7): z = 5 is reached after 2*sqrt(2) at y = -2.5.
    w3 = one(Cylinder(0, 0, 3, -5, 5))
    assert cast(w3, (0, -4.5, 7), (0, S2, -S2)) == pytest.approx(2 * math.sqrt(2))  # inside r = 3: the cap
    w2 = one(Cylinder(0, 0, 2, -5, 5))
    assert cast(w2, (0, -4.5, 7), (0, S2, -S2)) == pytest.approx(2.5 * math.sqrt(2))  # side: y = -2, z = 4.5


def test_cylinder_tangent():
    w = one(CYL)
    assert cast(w, (-10, 2, 0), (1, 0, 0)) == pytest.approx(10.0)
    assert cast(w, (-10, 2.001, 0), (1, 0, 0)) == math.inf


# ---- sphere -----------------------------------------------------------------------------------------------


def test_sphere():
    w = one(Sphere((10, 0, 0), 2))
    assert cast(w, (0, 0, 0), (1, 0, 0)) == pytest.approx(8.0)
    assert cast(w, (0, 1, 0), (1, 0, 0)) == pytest.approx(10 - math.sqrt(3))
    assert cast(w, (0, 3, 0), (1, 0, 0)) == math.inf
    assert cast(w, (10, 0, 1), (1, 0, 0)) == 0.0


# ---- seabed -----------------------------------------------------------------------------------------------


def test_flat_seabed():
    w = one(seabed=Seabed.flat(-10))
    assert cast(w, (0, 0, 0), (S2, 0, -S2)) == pytest.approx(10 * math.sqrt(2))
    assert cast(w, (0, 0, 0), (0, 0, 1)) == math.inf
    assert cast(w, (0, 0, 0), (1, 0, 0)) == math.inf
    assert cast(w, (0, 0, -11), (0, 0, 1)) == 0.0


def tilted(a=0.2):
    xs = -10 + np.arange(41.0)
    heights = np.tile(a * xs, (21, 1))  # (ny, nx)
    return Seabed.heightfield(-10, -10, 1.0, 1.0, heights)


def test_heightfield_tilted_plane():
    sb = tilted()
    assert sb.height(7.3, 1.7) == pytest.approx(0.2 * 7.3)
    assert sb.height(100.0, 0.0) == pytest.approx(0.2 * 30)  # clamped to the edge
    w = one(seabed=sb)
    assert cast(w, (7.3, 1.7, 10), (0, 0, -1)) == pytest.approx(10 - 0.2 * 7.3, abs=1e-6)
    c, s = math.cos(0.3), math.sin(0.3)
    assert cast(w, (0, 0, 10), (c, 0, -s)) == pytest.approx(10 / (s + 0.2 * c), abs=1e-6)
    assert cast(w, (0, 0, 10), (0, 0, 1)) == math.inf
    assert cast(w, (0, 0, -1), (1, 0, 0)) == 0.0  # below the surface


def test_heightfield_ridge():
    xs = np.arange(21.0)
    heights = np.tile(np.maximum(0.0, 5 - np.abs(xs - 10)), (3, 1))  # (3, 21)
    w = one(seabed=Seabed.heightfield(0, -1, 1.0, 1.0, heights))
    assert cast(w, (0, 0, 2), (1, 0, 0), max_range=30) == pytest.approx(7.0, abs=1e-6)
    assert cast(w, (20, 0, 2), (-1, 0, 0), max_range=30) == pytest.approx(7.0, abs=1e-6)
    assert cast(w, (0, 0, 6), (1, 0, 0), max_range=30) == math.inf
    assert cast(w, (0, 0, 2), (1, 0, 0), max_range=5) == math.inf


def test_heightfield_constant_matches_flat():
    rng = np.random.default_rng(3)
    n = 500
    o = rng.uniform([-20, -20, -3], [20, 20, 10], (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hf = one(seabed=Seabed.heightfield(-30, -30, 2.0, 2.0, np.full((31, 31), -2.0)))
    flat = one(seabed=Seabed.flat(-2.0))
    a, b = hf.ray_cast(None, o, d, 40.0), flat.ray_cast(None, o, d, 40.0)
    assert np.array_equal(np.isinf(a), np.isinf(b))
    assert a[np.isfinite(a)] == pytest.approx(b[np.isfinite(b)], abs=1e-6)
    assert np.isfinite(a).sum() > 100


# ---- clearance / altitude ---------------------------------------------------------------------------------


def test_clearance_box():
    w = one(Box((0, 0, 0), (1, 1, 1)))
    assert clear(w, (2, 3, 1.5)) == pytest.approx(math.sqrt(1 + 4 + 0.25))
    assert clear(w, (0.5, 0.5, 0.8)) == pytest.approx(-0.2)
    assert clear(w, (0.5, 3, 0.5)) == pytest.approx(2.0)


def test_clearance_cylinder():
    w = one(Cylinder(0, 0, 1, 0, 2))
    assert clear(w, (3, 0, 1)) == pytest.approx(2.0)
    assert clear(w, (0.5, 0, 3)) == pytest.approx(1.0)
    assert clear(w, (4, 0, 6)) == pytest.approx(5.0)  # radial 3, axial 4 off the rim
    assert clear(w, (0, 0, 1.9)) == pytest.approx(-0.1)
    assert clear(w, (0.7, 0, 1)) == pytest.approx(-0.3)


def test_clearance_sphere_seabed_empty():
    assert clear(one(Sphere((0, 0, 0), 1)), (3, 4, 0)) == pytest.approx(4.0)
    assert clear(one(Sphere((0, 0, 0), 1)), (0, 0, 0.5)) == pytest.approx(-0.5)
    w = one(seabed=Seabed.flat(-5))
    assert clear(w, (1, 2, 0)) == pytest.approx(5.0)
    assert float(w.altitude(0, np.array([[1.0, 2, 0]]))[0]) == pytest.approx(5.0)
    assert clear(one(seabed=tilted()), (5, 0, 3)) == pytest.approx(2.0)
    assert clear(one(), (1, 2, 3)) == math.inf
    assert float(one(Box((0, 0, 0), (1, 1, 1))).altitude(None, np.zeros((1, 3)))[0]) == math.inf
    w = one(Sphere((0, 0, 0), 1), seabed=Seabed.flat(-1.5))
    assert clear(w, (0, 0, -1.2)) == pytest.approx(0.2)  # seabed nearer than the sphere


# ---- batching ---------------------------------------------------------------------------------------------


def test_two_envs_same_ray():
    w = World.from_environments([Environment((Box((10, -1, -1), (12, 1, 1)),)),
                                 Environment((Sphere((20, 0, 0), 1),))])
    assert w.n_envs == 2
    o = np.zeros((2, 3))
    d = np.tile([1.0, 0, 0], (2, 1))
    assert w.ray_cast(np.array([0, 1]), o, d, 50.0) == pytest.approx([10.0, 19.0])
    assert w.ray_cast(1, o, d, 50.0) == pytest.approx([19.0, 19.0])
    assert w.clearance(np.array([1, 0]), o) == pytest.approx([19.0, 10.0])


def random_env(rng, hf=False, flat=False):
    obs = []
    for _ in range(rng.integers(0, 5)):
        lo = rng.uniform(-20, 20, 3)
        obs.append(Box(tuple(lo), tuple(lo + rng.uniform(0.5, 6, 3))))
    for _ in range(rng.integers(0, 5)):
        z0 = rng.uniform(-15, 5)
        obs.append(Cylinder(*rng.uniform(-20, 20, 2), rng.uniform(0.3, 4), z0, z0 + rng.uniform(1, 15)))
    for _ in range(rng.integers(0, 5)):
        obs.append(Sphere(tuple(rng.uniform(-20, 20, 3)), rng.uniform(0.3, 5)))
    seabed = None
    if flat:
        seabed = Seabed.flat(rng.uniform(-20, -8))
    elif hf:
        nx, ny = rng.integers(5, 30, 2)
        dx, dy = rng.uniform(1, 4, 2)
        xs, ys = np.meshgrid(np.arange(nx) * dx, np.arange(ny) * dy)
        h = -12 + 3 * np.sin(0.3 * xs) * np.cos(0.2 * ys) + rng.uniform(-0.5, 0.5)
        seabed = Seabed.heightfield(*rng.uniform(-30, -10, 2), dx, dy, h)
    return Environment(tuple(obs), seabed)


def random_rays(rng, n):
    o = rng.uniform([-25, -25, -18], [25, 25, 10], (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def test_batch_equals_one_at_a_time():
    rng = np.random.default_rng(0)
    envs = [random_env(rng, hf=i % 4 == 1, flat=i % 4 == 2) for i in range(16)]
    envs.append(Environment())
    w = World.from_environments(envs)
    n = 9000  # more than two analytic blocks (CHUNK rays each)
    o, d = random_rays(rng, n)
    env = rng.integers(0, len(envs), n)
    dist = w.ray_cast(env, o, d, 30.0)
    clr = w.clearance(env, o)
    alt = w.altitude(env, o)
    for e, sub in enumerate(envs):
        s = env == e
        single = World.single(sub)
        exp = single.ray_cast(None, o[s], d[s], 30.0)
        assert np.array_equal(np.isinf(dist[s]), np.isinf(exp))
        assert dist[s][np.isfinite(exp)] == pytest.approx(exp[np.isfinite(exp)], abs=1e-9)
        assert clr[s] == pytest.approx(single.clearance(0, o[s]), abs=1e-12)
        assert alt[s] == pytest.approx(single.altitude(0, o[s]), abs=1e-12)
        # the scalar-env path of the batched world agrees too
        assert np.array_equal(w.ray_cast(e, o[s], d[s], 30.0), dist[s])
    assert np.isfinite(dist).sum() > n // 6
    assert (dist == 0).sum() > 0


def sphere_trace(world, env, o, d, max_range, eps=1e-9, iters=20000):
    t = np.zeros(len(o))
    active = np.ones(len(o), bool)
    for _ in range(iters):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        c = world.clearance(env[idx], o[idx] + t[idx, None] * d[idx])
        stop = c < eps
        t[idx[~stop]] += c[~stop]
        active[idx[stop]] = False
        active[t > max_range] = False
    t[t > max_range] = np.inf
    return t


def test_ray_cast_matches_sphere_tracing():
    rng = np.random.default_rng(1)
    envs = [random_env(rng, flat=i % 3 == 0) for i in range(6)]
    w = World.from_environments(envs)
    n = 1500
    o, d = random_rays(rng, n)
    env = rng.integers(0, len(envs), n)
    got = w.ray_cast(env, o, d, 40.0)
    ref = sphere_trace(w, env, o, d, 40.0)
    assert np.array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(got)
    assert got[fin] == pytest.approx(ref[fin], abs=1e-4)
    assert fin.sum() > n // 6


def test_mirroring():
    rng = np.random.default_rng(2)
    envs = [random_env(rng, hf=i % 2 == 0, flat=i % 3 == 0) for i in range(8)]
    w = World.from_environments(envs)
    wm = w.mirrored_y(3.5)
    assert wm.environments[0] == envs[0].mirrored_y(3.5)
    assert wm.mirrored_y(3.5).environments[1] == envs[1]
    n = 3000
    o, d = random_rays(rng, n)
    env = rng.integers(0, len(envs), n)
    om, dm = o.copy(), d.copy()
    om[:, 1] = 7.0 - o[:, 1]
    dm[:, 1] = -d[:, 1]
    a, b = w.ray_cast(env, o, d, 30.0), wm.ray_cast(env, om, dm, 30.0)
    assert np.array_equal(np.isinf(a), np.isinf(b))
    assert a[np.isfinite(a)] == pytest.approx(b[np.isfinite(b)], abs=1e-6)
    assert w.clearance(env, o) == pytest.approx(wm.clearance(env, om), abs=1e-9)


def test_primitive_mirrors():
    assert Box((0, 1, 0), (1, 3, 1)).mirrored_y(0) == Box((0, -3, 0), (1, -1, 1))
    assert Cylinder(1, 2, 1, 0, 1).mirrored_y(1) == Cylinder(1, 0, 1, 0, 1)
    assert Sphere((1, 2, 3), 1).mirrored_y(0) == Sphere((1, -2, 3), 1)
    assert Seabed.flat(-3).mirrored_y(5) == Seabed.flat(-3)
    hf = Seabed.heightfield(0, 1, 1.0, 2.0, [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])  # y = 1, 3, 5
    m = hf.mirrored_y(0)  # y = -5, -3, -1
    assert m.y0 == pytest.approx(-5)
    assert m.height(0.5, -2.0) == pytest.approx(hf.height(0.5, 2.0))
    assert hash(hf) == hash(Seabed.heightfield(0, 1, 1.0, 2.0, hf.height_array))


# ---- validation -------------------------------------------------------------------------------------------


def test_primitive_validation():
    with pytest.raises(ValueError, match="Sphere: radius must be > 0, got -1"):
        Sphere((0, 0, 0), -1)
    with pytest.raises(ValueError, match="Cylinder: radius must be > 0"):
        Cylinder(0, 0, 0, 0, 1)
    with pytest.raises(ValueError, match="z_max must be > z_min"):
        Cylinder(0, 0, 1, 2, 1)
    with pytest.raises(ValueError, match="Box: hi must be > lo on every axis"):
        Box((0, 0, 0), (1, 0, 1))
    with pytest.raises(ValueError, match="Box: lo must have 3 components"):
        Box((0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="dx and dy must be > 0"):
        Seabed.heightfield(0, 0, 0.0, 1.0, [[0.0]])
    with pytest.raises(ValueError, match="2-D"):
        Seabed.heightfield(0, 0, 1.0, 1.0, [0.0, 1.0])
    with pytest.raises(ValueError, match="obstacle 0 must be a Box"):
        Environment(("box",))
    with pytest.raises(ValueError, match="at least one environment"):
        World.from_environments([])


def test_query_validation():
    w = World.from_environments([Environment((BOX,)), Environment()])
    o = np.zeros((2, 3))
    d = np.tile([1.0, 0, 0], (2, 1))
    with pytest.raises(ValueError, match=r"origins must have shape \(R, 3\)"):
        w.ray_cast(0, np.zeros((2, 2)), d, 10.0)
    with pytest.raises(ValueError, match="origins must be finite"):
        w.ray_cast(0, np.full((2, 3), np.nan), d, 10.0)
    with pytest.raises(ValueError, match="directions must be unit vectors"):
        w.ray_cast(0, o, 2 * d, 10.0)
    with pytest.raises(ValueError, match="directions shape"):
        w.ray_cast(0, o, d[:1], 10.0)
    with pytest.raises(ValueError, match="env index out of range"):
        w.ray_cast(np.array([0, 2]), o, d, 10.0)
    with pytest.raises(ValueError, match="env index out of range"):
        w.clearance(-1, o)
    with pytest.raises(ValueError, match="env must have shape"):
        w.ray_cast(np.array([0, 1, 1]), o, d, 10.0)
    with pytest.raises(ValueError, match="env indices must be integers"):
        w.altitude(np.array([0.0, 1.0]), o)
    with pytest.raises(ValueError, match="max_range must be"):
        w.ray_cast(0, o, d, -1.0)
    with pytest.raises(ValueError, match=r"points must have shape \(R, 3\)"):
        w.clearance(0, np.zeros(3))


def test_empty_and_sizes():
    w = one()
    assert w.ray_cast(None, np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1)), 5.0).tolist() == [math.inf] * 3
    assert w.ray_cast(None, np.zeros((0, 3)), np.zeros((0, 3)), 5.0).shape == (0,)


def test_large_batch_agrees_with_each_ray_cast_alone():
    """60,000 rays over 1,000 padded environments, in chunks: each ray's range is the one its environment
    gives it cast alone (300 sampled rays, across chunk boundaries), and every range is in [0, 20] or inf."""
    rng = np.random.default_rng(5)
    envs = []
    for _ in range(1000):
        obs = [Box(tuple(lo), tuple(lo + 2)) for lo in rng.uniform(-30, 30, (3, 3))]
        obs += [Cylinder(*rng.uniform(-30, 30, 2), 1.5, -20, 5) for _ in range(4)]
        obs += [Sphere(tuple(c), 2.0) for c in rng.uniform(-30, 30, (3, 3))]
        envs.append(Environment(tuple(obs), Seabed.flat(-20)))
    w = World.from_environments(envs)
    n = 60_000
    o, d = random_rays(rng, n)
    env = rng.integers(0, 1000, n)
    dist = w.ray_cast(env, o, d, 20.0)
    assert dist.shape == (n,)
    assert ((dist >= 0) & (dist <= 20.0) | np.isinf(dist)).all()
    sample = rng.choice(n, 300, replace=False)
    alone = np.array([World.from_environments([envs[env[i]]]).ray_cast(None, o[i:i + 1], d[i:i + 1], 20.0)[0]
                      for i in sample])
    assert np.array_equal(dist[sample], alone)
    assert np.isfinite(alone).sum() > 30  # enough hits among them to mean something


# ---- the broad phase: obstacles beyond the range are skipped, never one that can be hit ------------------


@pytest.mark.parametrize("solid, ahead", [
    (lambda x: Sphere((x + 5.0, 0.0, 0.0), 5.0), 0.0),  # the surface x m ahead
    (lambda x: Box((x, -1.0, -1.0), (x + 40.0, 1.0, 1.0)), 0.0),  # a long box: its bounding sphere is big
    (lambda x: Cylinder(x + 3.0, 0.0, 3.0, -50.0, 50.0), 0.0),  # a tall cylinder
])
def test_the_broad_phase_keeps_what_the_range_reaches(solid, ahead):
    """A surface 1 mm inside the range is hit at its distance, 1 mm beyond it is not, for each solid (the
    broad phase tests bounding spheres, larger than the solid)."""
    for x, want in ((49.999, 49.999), (50.001, math.inf)):
        w = one(solid(x))
        assert cast(w, (0, 0, 0), (1, 0, 0), 50.0) == pytest.approx(want, abs=1e-9)


def test_runs_of_rays_per_origin_answer_as_single_rays():
    """Rays in runs of one origin (a vehicle's beams) give the ranges they give one by one, with exact axis
    directions (parallel to slab faces) and origins on faces among them."""
    rng = np.random.default_rng(3)
    envs = [random_env(rng, hf=i % 5 == 1, flat=i % 5 == 2) for i in range(40)]
    w = World.from_environments(envs)
    k, g = 6, 700
    og = rng.uniform(-25, 25, (g, 3))
    for i, e in enumerate(envs[:20]):  # some origins exactly on a box face
        box = next((o for o in e.obstacles if isinstance(o, Box)), None)
        if box is not None:
            og[i] = (box.lo[0], 0.5 * (box.lo[1] + box.hi[1]), box.hi[2])
    d = rng.normal(size=(g, k, 3))
    d[:, :3] = np.eye(3)[None]  # exact axes
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    env = np.repeat(np.arange(g) % len(envs), k)
    o = np.repeat(og, k, axis=0)
    runs = w.ray_cast(env, o, d.reshape(-1, 3), 30.0, rays_per_origin=k)
    assert np.array_equal(runs, w.ray_cast(env, o, d.reshape(-1, 3), 30.0))
    sample = rng.choice(g * k, 200, replace=False)
    alone = [World.single(envs[env[i]]).ray_cast(None, o[i:i + 1], d.reshape(-1, 3)[i:i + 1], 30.0)[0]
             for i in sample]
    assert np.array_equal(runs[sample], alone)
    assert np.isfinite(runs).sum() > g  # enough hits to mean something


def test_ray_cast_returns_the_clearance_of_each_origin():
    """``clearance=True`` gives each run's origin exactly the clearance that ``clearance`` computes, with every
    kind of solid and seabed, empty environments, origins inside solids, and the single-env path; the ranges
    are those of the call without it."""
    rng = np.random.default_rng(11)
    envs = [random_env(rng, hf=i % 5 == 1, flat=i % 5 == 2) for i in range(30)] + [Environment()]
    w = World.from_environments(envs)
    k, g = 6, 5000  # more than one analytic block
    og = rng.uniform([-25, -25, -18], [25, 25, 10], (g, 3))
    d = rng.normal(size=(g * k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    env_g = np.arange(g) % len(envs)
    env, o = np.repeat(env_g, k), np.repeat(og, k, axis=0)
    dist, clr = w.ray_cast(env, o, d, 30.0, rays_per_origin=k, clearance=True)
    assert np.array_equal(dist, w.ray_cast(env, o, d, 30.0, rays_per_origin=k))
    assert np.array_equal(clr, w.clearance(env_g, og))
    assert (clr < 0).any() and np.isinf(clr).any() and np.isfinite(clr).sum() > g // 2
    in_order = np.arange(len(envs))  # consecutive environments, one run each: the per-env fields as a slice
    dist_s, clr_s = w.ray_cast(np.repeat(in_order, k), o[:k * len(envs)], d[:k * len(envs)], 30.0,
                               rays_per_origin=k, clearance=True)
    assert np.array_equal(dist_s, dist[:k * len(envs)]) and np.array_equal(clr_s, clr[:len(envs)])
    single = World.single(envs[0])
    one_dist, one_clr = single.ray_cast(None, o[:6 * 50], d[:6 * 50], 30.0, rays_per_origin=k, clearance=True)
    assert np.array_equal(one_dist, single.ray_cast(None, o[:6 * 50], d[:6 * 50], 30.0, rays_per_origin=k))
    assert np.array_equal(one_clr, single.clearance(None, og[:50]))
    empty = World.single(Environment()).ray_cast(None, o[:6], d[:6], 30.0, rays_per_origin=k, clearance=True)
    assert np.isinf(empty[1]).all() and empty[1].shape == (1,)


def test_a_range_per_ray_answers_as_each_ray_cast_with_its_own_range():
    """Runs of rays with ranges of their own (five sonars and a longer altimeter): each ray's distance is the
    one a cast at the longest range gives, cut at the ray's own range (the height field's root search runs
    over the longest), over every kind of solid and seabed; a bad range is refused."""
    rng = np.random.default_rng(5)
    envs = [random_env(rng, hf=i % 5 == 1, flat=i % 5 == 2) for i in range(30)]
    w = World.from_environments(envs)
    k, g = 6, 3000
    ranges = np.array([12.0] * 5 + [30.0])
    og = rng.uniform([-25, -25, -18], [25, 25, 10], (g, 3))
    d = rng.normal(size=(g * k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    env, o = np.repeat(np.arange(g) % len(envs), k), np.repeat(og, k, axis=0)
    got = w.ray_cast(env, o, d, ranges, rays_per_origin=k).reshape(g, k)
    short = w.ray_cast(env, o, d, 12.0, rays_per_origin=k).reshape(g, k)
    long = w.ray_cast(env, o, d, 30.0, rays_per_origin=k).reshape(g, k)
    assert np.array_equal(got, np.where(long <= ranges, long, np.inf))
    fin = np.isfinite(short[:, :5])  # and a cast at the short range finds the same echoes, to a micrometre
    assert np.array_equal(np.isfinite(got[:, :5]), fin)
    assert np.abs(got[:, :5][fin] - short[:, :5][fin]).max() < 1e-6
    assert (np.isfinite(long[:, :5]) & ~np.isfinite(short[:, :5])).any()  # the short rays' range mattered
    assert (np.isfinite(long[:, 5]) & ~np.isfinite(short[:, 5])).any()  # and so did the long ray's
    for bad, match in ((np.ones(5), r"one range per ray of a run, shape \(6,\)"),
                       (np.array([1.0] * 5 + [0.0]), "every max_range must be a finite float > 0"),
                       (np.array([1.0] * 5 + [np.inf]), "every max_range must be a finite float > 0")):
        with pytest.raises(ValueError, match=match):
            w.ray_cast(env, o, d, bad, rays_per_origin=k)


def test_rays_per_origin_is_checked():
    w = one(BOX)
    o, d = np.zeros((4, 3)), np.tile([1.0, 0, 0], (4, 1))
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="rays_per_origin must be an integer >= 1"):
            w.ray_cast(None, o, d, 10.0, rays_per_origin=bad)
    with pytest.raises(ValueError, match="4 rays are not whole runs of rays_per_origin=3"):
        w.ray_cast(None, o, d, 10.0, rays_per_origin=3)
    o[3] = 1.0
    with pytest.raises(ValueError, match="must share one origin and env"):
        w.ray_cast(None, o, d, 10.0, rays_per_origin=2)


def test_clearance_is_the_nearest_obstacle_of_all():
    """The broad phase of the distance query measures only obstacles that can be the nearest: over random
    points (inside solids too) it equals the minimum over one-obstacle worlds of every obstacle."""
    rng = np.random.default_rng(8)
    envs = [random_env(rng) for _ in range(30)]
    envs = [e for e in envs if e.obstacles]
    w = World.from_environments(envs)
    n = 3000
    env = rng.integers(0, len(envs), n)
    p = rng.uniform(-25, 25, (n, 3))
    got = w.clearance(env, p)
    for e, sub in enumerate(envs):
        s = env == e
        brute = np.min([World.single(Environment((ob,))).clearance(0, p[s]) for ob in sub.obstacles], axis=0)
        assert np.array_equal(got[s], brute)
    assert (got < 0).sum() > 10  # points inside solids among them


@pytest.mark.parametrize("steps", [1, 3, 4, 20])
def test_the_heightfield_bisection_ends_where_one_step_at_a_time_ends(steps):
    """``_bisect`` evaluates the terrain at every midpoint a few steps could visit, all at once: its brackets
    are bit for bit those of the step-by-step bisection, on a bumpy terrain with several crossings."""
    from fnn_torch.sim.world import _bisect

    rng = np.random.default_rng(steps)
    a = rng.uniform(1.0, 3.0, 300)

    def f(rows, t):  # the ray's height above a bumpy terrain: positive at lo, not at hi
        return np.sin(a[rows] * t) + 0.3 * np.cos(7.0 * t) - 0.2

    lo, hi = np.zeros(300), np.full(300, 2.5)
    rows = np.flatnonzero((f(np.arange(300), lo) > 0) & (f(np.arange(300), hi) <= 0))
    lo, hi = lo[rows], hi[rows]
    want_lo, want_hi = lo.copy(), hi.copy()
    for _ in range(steps):
        mid = 0.5 * (want_lo + want_hi)
        below = f(rows, mid) <= 0
        want_lo, want_hi = np.where(below, want_lo, mid), np.where(below, mid, want_hi)
    got_lo, got_hi = _bisect(f, rows, lo, hi, steps)
    assert rows.size > 50 and np.array_equal(got_lo, want_lo) and np.array_equal(got_hi, want_hi)
    assert (f(rows, got_lo) > 0).all() and (f(rows, got_hi) <= 0).all()
