"""Obstacle primitives and a batched world answering vectorised ray-cast, clearance and altitude queries.

Reference: slab method after T. L. Kay and J. T. Kajiya, "Ray tracing complex scenes", SIGGRAPH 1986;
signed distances after I. Quilez, "Distance functions" (iquilezles.org/articles/distfunctions).

Conventions: x, y horizontal, z up, metres, float64.  A :class:`World` packs E environments into padded
per-type arrays so that every query is vectorised over rays / points that may each belong to a different
environment.  ``ray_cast`` returns ``np.inf`` where nothing is hit within ``max_range`` and ``0`` where the
origin is inside (or on the surface of) a solid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Box", "Cylinder", "Environment", "Seabed", "Sphere", "World"]

Vec3 = tuple[float, float, float]

#: Tolerance on ``|direction| - 1`` accepted by :meth:`World.ray_cast`.
UNIT_TOL = 1e-6
#: Bisection steps refining a heightfield hit inside its bracket of half a cell: the error is below
#: half a cell / 2^21 (1.2e-6 m for 5 m cells) on any terrain.
HF_BISECTION_STEPS = 20
#: Bisection steps per evaluation of the terrain: the 2^4 - 1 midpoints that four steps could visit are
#: evaluated at once, each computed as the step-by-step bisection computes it, so the result is the same
HF_BISECTION_LEVELS = 4
#: Samples per call when marching a ray over a heightfield (in steps of half a cell).
HF_MARCH_CHUNK = 8


def _vec3(name: str, what: str, v) -> Vec3:
    try:
        t = tuple(float(c) for c in v)
    except TypeError as exc:
        raise ValueError(f"{name}: {what} must be a sequence of 3 floats, got {v!r}") from exc
    if len(t) != 3:
        raise ValueError(f"{name}: {what} must have 3 components, got {len(t)}: {v!r}")
    if not all(math.isfinite(c) for c in t):
        raise ValueError(f"{name}: {what} must be finite, got {t}")
    return t  # type: ignore[return-value]


def _finite(name: str, what: str, v) -> float:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name}: {what} must be finite, got {v!r}")
    return f


# ----------------------------------------------------------------------------------------------------------
# Primitives
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    """Solid axis-aligned box ``lo <= p <= hi`` (m)."""

    lo: Vec3
    hi: Vec3

    def __post_init__(self) -> None:
        lo = _vec3("Box", "lo", self.lo)
        hi = _vec3("Box", "hi", self.hi)
        if not all(h > lo_ for lo_, h in zip(lo, hi, strict=True)):
            raise ValueError(f"Box: hi must be > lo on every axis, got lo={lo}, hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def mirrored_y(self, y0: float) -> Box:
        """Mirror image across the plane ``y = y0``."""
        y0 = float(y0)
        lo, hi = self.lo, self.hi
        return Box((lo[0], 2 * y0 - hi[1], lo[2]), (hi[0], 2 * y0 - lo[1], hi[2]))


@dataclass(frozen=True)
class Cylinder:
    """Solid vertical cylinder with axis at ``(x, y)``, flat caps at ``z_min`` and ``z_max`` (m)."""

    x: float
    y: float
    radius: float
    z_min: float
    z_max: float

    def __post_init__(self) -> None:
        for f in ("x", "y", "radius", "z_min", "z_max"):
            object.__setattr__(self, f, _finite("Cylinder", f, getattr(self, f)))
        if not self.radius > 0:
            raise ValueError(f"Cylinder: radius must be > 0, got {self.radius:g}")
        if not self.z_max > self.z_min:
            raise ValueError(
                f"Cylinder: z_max must be > z_min, got z_min={self.z_min:g}, z_max={self.z_max:g}"
            )

    def mirrored_y(self, y0: float) -> Cylinder:
        """Mirror image across the plane ``y = y0``."""
        return Cylinder(self.x, 2 * float(y0) - self.y, self.radius, self.z_min, self.z_max)


@dataclass(frozen=True)
class Sphere:
    """Solid sphere (m)."""

    center: Vec3
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3("Sphere", "center", self.center))
        r = _finite("Sphere", "radius", self.radius)
        if not r > 0:
            raise ValueError(f"Sphere: radius must be > 0, got {r:g}")
        object.__setattr__(self, "radius", r)

    def mirrored_y(self, y0: float) -> Sphere:
        """Mirror image across the plane ``y = y0``."""
        c = self.center
        return Sphere((c[0], 2 * float(y0) - c[1], c[2]), self.radius)


@dataclass(frozen=True)
class Seabed:
    """Seabed, solid below its surface: flat (``z`` set) or a height field (``heights`` set).

    Build with :meth:`flat` or :meth:`heightfield`.  For a height field the height at
    ``(x0 + i*dx, y0 + j*dy)`` is ``heights[j][i]``; it is bilinearly interpolated inside the grid and
    clamped to the edge values outside.  ``heights`` is stored as a tuple of tuples (hashable, compared by
    value); a read-only numpy copy is cached for the queries.
    """

    z: float | None = None
    x0: float = 0.0
    y0: float = 0.0
    dx: float = 1.0
    dy: float = 1.0
    heights: tuple[tuple[float, ...], ...] | None = None
    _h: np.ndarray = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if (self.z is None) == (self.heights is None):
            raise ValueError("Seabed: exactly one of z (flat) or heights (height field) must be given")
        for f in ("x0", "y0", "dx", "dy"):
            object.__setattr__(self, f, _finite("Seabed", f, getattr(self, f)))
        if self.z is not None:
            object.__setattr__(self, "z", _finite("Seabed", "z", self.z))
            h = np.full((1, 1), self.z)
        else:
            if not (self.dx > 0 and self.dy > 0):
                raise ValueError(f"Seabed: dx and dy must be > 0, got dx={self.dx:g}, dy={self.dy:g}")
            try:
                h = np.array(self.heights, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError("Seabed: heights must be a rectangular 2-D array of floats") from exc
            if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
                raise ValueError(f"Seabed: heights must be a non-empty 2-D array (ny, nx), got {h.shape}")
            if not np.isfinite(h).all():
                raise ValueError("Seabed: heights must be finite")
            object.__setattr__(self, "heights", tuple(tuple(float(v) for v in row) for row in h))
        h.setflags(write=False)
        object.__setattr__(self, "_h", h)

    @classmethod
    def flat(cls, z: float) -> Seabed:
        """Flat seabed at height ``z`` (m)."""
        return cls(z=z)

    @classmethod
    def heightfield(cls, x0: float, y0: float, dx: float, dy: float, heights) -> Seabed:
        """Height field; ``heights`` has shape (ny, nx), ``heights[j, i]`` at ``(x0 + i*dx, y0 + j*dy)``."""
        return cls(x0=x0, y0=y0, dx=dx, dy=dy, heights=np.asarray(heights, dtype=np.float64).tolist())

    @property
    def is_flat(self) -> bool:
        return self.z is not None

    @property
    def height_array(self) -> np.ndarray:
        """Read-only heights, shape (ny, nx) (a (1, 1) array holding ``z`` for a flat seabed)."""
        return self._h

    @property
    def max_height(self) -> float:
        return float(self._h.max())

    def height(self, x, y) -> np.ndarray:
        """Seabed height (m) at horizontal positions ``x``, ``y`` (broadcast arrays, m)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        if self.z is not None:
            return np.full(x.shape, self.z)
        ny, nx = self._h.shape
        return _bilinear(self._h.ravel(), 0, nx, nx, ny, self.x0, self.y0, self.dx, self.dy, x, y)

    def mirrored_y(self, y0: float) -> Seabed:
        """Mirror image across the plane ``y = y0``: rows reversed, grid origin moved to the new first row."""
        if self.z is not None:
            return self
        ny = self._h.shape[0]
        new_y0 = 2 * float(y0) - self.y0 - (ny - 1) * self.dy
        return Seabed.heightfield(self.x0, new_y0, self.dx, self.dy, self._h[::-1])


def _bisect(f, rows, lo, hi, steps: int = HF_BISECTION_STEPS, levels: int = HF_BISECTION_LEVELS):
    """``steps`` bisection steps of the brackets [lo, hi] (A,) of the rays ``rows``, where f(rows, t) <= 0 at
    hi and > 0 at lo: (lo, hi) after them, exactly as one step at a time computes them.

    Each call of f takes every midpoint that ``levels`` steps could visit (a tree of 2^levels - 1 per ray,
    each node the midpoint 0.5 (a + b) of its interval, as the step-by-step bisection forms it); the walk
    down the tree then follows the signs."""
    take = np.arange(len(rows))
    while steps > 0:
        depth = min(levels, steps)
        node_lo, node_hi, mids = [lo], [hi], []
        for k in range(2 ** depth - 1):  # node k's children: 2k + 1 = (lo, mid), 2k + 2 = (mid, hi)
            mid = 0.5 * (node_lo[k] + node_hi[k])
            mids.append(mid)
            node_lo += [node_lo[k], mid]
            node_hi += [mid, node_hi[k]]
        mids = np.stack(mids, axis=1)  # (A, nodes)
        below = (f(np.repeat(rows, mids.shape[1]), mids.reshape(-1)) <= 0).reshape(mids.shape)
        node = np.zeros(len(rows), dtype=np.intp)
        for _ in range(depth):
            mid, down = mids[take, node], below[take, node]
            lo, hi = np.where(down, lo, mid), np.where(down, mid, hi)
            node = 2 * node + np.where(down, 1, 2)
        steps -= depth
    return lo, hi


def _bilinear(flat, base, stride, nx, ny, x0, y0, dx, dy, x, y) -> np.ndarray:
    """Clamped bilinear lookup in a row-major grid of row ``stride`` starting at ``flat[base]``.

    Every argument but ``flat`` and ``stride`` may be a per-point array (broadcast with x).
    """
    fx = np.clip((x - x0) / dx, 0.0, nx - 1)  # (R,)
    fy = np.clip((y - y0) / dy, 0.0, ny - 1)  # (R,)
    i0 = np.minimum(fx.astype(np.intp), np.maximum(nx - 2, 0))  # (R,) lower corner, keeps i0 + 1 in range
    j0 = np.minimum(fy.astype(np.intp), np.maximum(ny - 2, 0))
    tx = fx - i0  # (R,) in [0, 1]; 0 on one-cell-wide grids
    ty = fy - j0
    i1 = np.minimum(i0 + 1, nx - 1)
    j1 = np.minimum(j0 + 1, ny - 1)
    r0 = base + j0 * stride
    r1 = base + j1 * stride
    h00 = flat[r0 + i0]
    h10 = flat[r0 + i1]
    h01 = flat[r1 + i0]
    h11 = flat[r1 + i1]
    return (h00 + tx * (h10 - h00)) + ty * ((h01 + tx * (h11 - h01)) - (h00 + tx * (h10 - h00)))


Obstacle = Box | Cylinder | Sphere


@dataclass(frozen=True)
class Environment:
    """One static scene: obstacles plus an optional seabed."""

    obstacles: tuple[Obstacle, ...] = ()
    seabed: Seabed | None = None

    def __post_init__(self) -> None:
        obs = tuple(self.obstacles)
        for i, o in enumerate(obs):
            if not isinstance(o, Box | Cylinder | Sphere):
                raise ValueError(f"Environment: obstacle {i} must be a Box, Cylinder or Sphere, got {o!r}")
        if self.seabed is not None and not isinstance(self.seabed, Seabed):
            raise ValueError(f"Environment: seabed must be a Seabed or None, got {type(self.seabed)}")
        object.__setattr__(self, "obstacles", obs)

    def mirrored_y(self, y0: float) -> Environment:
        """Mirror image across the plane ``y = y0``."""
        sb = None if self.seabed is None else self.seabed.mirrored_y(y0)
        return Environment(tuple(o.mirrored_y(y0) for o in self.obstacles), sb)


# ----------------------------------------------------------------------------------------------------------
# Batched world
# ----------------------------------------------------------------------------------------------------------


#: Coordinate of the far-away sentinel solids that pad environments with fewer obstacles of a type.  Rays
#: (finite origins, range << 1e150 m) can never reach them, so the kernels need no per-obstacle mask.
PAD_FAR = 1e150
#: Points per block of the distance queries, and a quarter of the rays per block of the analytic ray
#: casts: keeps the (block, M) temporaries small enough to be recycled by the allocator (large ones are
#: mmap'd and page-faulted afresh each time, ~8x slower).
CHUNK = 4096
#: Rays per block of the height-field march (its temporaries are (R,) so blocks can be larger).
HF_CHUNK = 16384


def _pad(rows_per_env: list[list[tuple[float, ...]]], pad_row: tuple[float, ...]):
    """Pack ragged per-env rows into (E, M, width) + (E, M) mask, padding with a sentinel row."""
    e = len(rows_per_env)
    m = max((len(r) for r in rows_per_env), default=0)
    arr = np.empty((e, m, len(pad_row)))
    arr[:] = pad_row
    mask = np.zeros((e, m), dtype=bool)
    for i, rows in enumerate(rows_per_env):
        if rows:
            arr[i, : len(rows)] = rows
            mask[i, : len(rows)] = True
    return arr, mask


def _span(env: np.ndarray):
    """``env`` as a slice when it lists consecutive environments (a batch of flights in order), so that
    per-env fields are read as views, not gathered; otherwise ``env`` itself."""
    if len(env) and env[-1] - env[0] == len(env) - 1 and (np.diff(env) == 1).all():
        return slice(int(env[0]), int(env[-1]) + 1)
    return env


def _min_into(best: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """best[r] = min(best[r], every value of a pair of row r), for pairs sorted by row (``rows`` (P,))."""
    first = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    at = rows[first]
    best[at] = np.minimum(best[at], np.minimum.reduceat(values, first, axis=0))


def _pair_env(env, rows: np.ndarray):
    """The environment of each pair whose ray / point is ``rows``: int, slice or (R,) ``env``."""
    if isinstance(env, slice):
        return env.start + rows
    return env if isinstance(env, int) else env[rows]


class World:
    """A batch of E environments packed in padded per-type arrays for vectorised queries.

    Attributes
    ----------
    environments : tuple[Environment, ...]
        The source environments, index = environment id.
    boxes_lo, boxes_hi : ndarray, shape (E, Mb, 3)
        Padded slots (``box_mask`` false) hold sentinel solids ``PAD_FAR`` m away, as for the other types.
    box_mask : ndarray of bool, shape (E, Mb)
    cylinders : ndarray, shape (E, Mc, 5)
        Columns x, y, radius, z_min, z_max.
    cylinder_mask : ndarray of bool, shape (E, Mc)
    spheres : ndarray, shape (E, Ms, 4)
        Columns cx, cy, cz, radius.
    sphere_mask : ndarray of bool, shape (E, Ms)
    seabed_z : ndarray, shape (E,)
        Flat seabed height, ``-inf`` where the environment has no flat seabed.
    hf_heights : ndarray, shape (E, NY, NX)
        Height fields padded to the largest grid (padding never read).
    hf_params : ndarray, shape (E, 4)
        x0, y0, dx, dy per environment.
    hf_shape : ndarray of int, shape (E, 2)
        nx, ny per environment.
    hf_mask : ndarray of bool, shape (E,)
    """

    def __init__(self, environments: Sequence[Environment]):
        envs = tuple(environments)
        if not envs:
            raise ValueError("World: need at least one environment")
        for i, e in enumerate(envs):
            if not isinstance(e, Environment):
                raise ValueError(f"World: environment {i} must be an Environment, got {type(e)}")
        self.environments = envs
        n = len(envs)

        # a batch of flights often shares environment objects: pack each once, then copy rows
        first: dict[int, int] = {}
        shared, row = [], np.empty(n, dtype=np.intp)  # the distinct environments; the one of each env
        for i, e in enumerate(envs):
            if id(e) not in first:
                first[id(e)] = len(shared)
                shared.append(e)
            row[i] = first[id(e)]
        boxes = [[(*o.lo, *o.hi) for o in e.obstacles if isinstance(o, Box)] for e in shared]
        cyls = [[(o.x, o.y, o.radius, o.z_min, o.z_max) for o in e.obstacles if isinstance(o, Cylinder)]
                for e in shared]
        sphs = [[(*o.center, o.radius) for o in e.obstacles if isinstance(o, Sphere)] for e in shared]
        far, far2 = PAD_FAR, 2 * PAD_FAR
        b, self.box_mask = (a[row] for a in _pad(boxes, (far, far, far, far2, far2, far2)))
        self.boxes_lo = b[..., :3]
        self.boxes_hi = b[..., 3:]
        self.cylinders, self.cylinder_mask = (a[row] for a in _pad(cyls, (far, far, 1.0, 0.0, 1.0)))
        self.spheres, self.sphere_mask = (a[row] for a in _pad(sphs, (far, far, far, 1.0)))
        # Kernels work on (M, R) arrays: the long ray axis innermost keeps numpy's inner loops long and
        # reductions over obstacles cheap, hence each kind's fields as one contiguous (F, M, E) table, whose
        # (M, E) rows are gathered along axis 1 and whose flat (F, M * E) view gathers many pairs at once.
        tables = {kind: np.ascontiguousarray(a.transpose(2, 1, 0))
                  for kind, a in (("boxes", b), ("cylinders", self.cylinders), ("spheres", self.spheres))}
        # each slot's bounding sphere, centre x, y, z and radius, each (M, E), for the broad phase of the
        # distance queries; the centre lies inside the solid
        cyl, sph = self.cylinders, self.spheres
        box_c = 0.5 * (b[..., :3] + b[..., 3:])
        bounds = {
            "boxes": (*np.moveaxis(box_c, -1, 0), 0.5 * np.linalg.norm(b[..., 3:] - b[..., :3], axis=-1)),
            "cylinders": (cyl[..., 0], cyl[..., 1], 0.5 * (cyl[..., 3] + cyl[..., 4]),
                          np.hypot(cyl[..., 2], 0.5 * (cyl[..., 4] - cyl[..., 3]))),
            "spheres": (sph[..., 0], sph[..., 1], sph[..., 2], sph[..., 3]),
        }
        self._bounds = {k: tuple(np.ascontiguousarray(a.T) for a in v) for k, v in bounds.items()}
        # each kind of solid: its (M, E) fields, its ray-entry kernel, its distance kernel and its flat table
        kernels = {"boxes": (self._ray_boxes, self._box_distance),
                   "cylinders": (self._ray_cylinders, self._cylinder_distance),
                   "spheres": (self._ray_spheres, self._sphere_distance)}
        self._solids = {kind: (list(t), *kernels[kind], t.reshape(len(t), -1)) for kind, t in tables.items()}

        self.seabed_z = np.array([e.seabed.z if e.seabed is not None and e.seabed.is_flat else -np.inf
                                  for e in envs])
        self._has_flat = bool(np.isfinite(self.seabed_z).any())

        hfs = [e.seabed if e.seabed is not None and not e.seabed.is_flat else None for e in envs]
        self.hf_mask = np.array([h is not None for h in hfs], dtype=bool)
        self._has_hf = bool(self.hf_mask.any())
        ny_max = max((h.height_array.shape[0] for h in hfs if h is not None), default=1)
        nx_max = max((h.height_array.shape[1] for h in hfs if h is not None), default=1)
        self.hf_heights = np.zeros((n, ny_max, nx_max))
        self.hf_params = np.tile([0.0, 0.0, 1.0, 1.0], (n, 1))
        self.hf_shape = np.ones((n, 2), dtype=np.intp)
        self._hf_max = np.full(n, -np.inf)
        for i, h in enumerate(hfs):
            if h is None:
                continue
            a = h.height_array
            self.hf_heights[i, : a.shape[0], : a.shape[1]] = a
            self.hf_params[i] = (h.x0, h.y0, h.dx, h.dy)
            self.hf_shape[i] = (a.shape[1], a.shape[0])
            self._hf_max[i] = a.max()
        self._hf_flat = self.hf_heights.ravel()
        self._hf_step = 0.5 * np.minimum(self.hf_params[:, 2], self.hf_params[:, 3])  # (E,) march step, m

    # ---- construction -----------------------------------------------------------------------------------

    @classmethod
    def from_environments(cls, envs: Sequence[Environment]) -> World:
        """Pack a sequence of environments; ray / point ``env`` indices refer to positions in ``envs``."""
        return cls(envs)

    @classmethod
    def single(cls, env: Environment) -> World:
        """World holding one environment (index 0)."""
        return cls((env,))

    @property
    def n_envs(self) -> int:
        return len(self.environments)

    def mirrored_y(self, y0: float) -> World:
        """World of every environment mirrored across the plane ``y = y0``."""
        return World(tuple(e.mirrored_y(y0) for e in self.environments))

    def __repr__(self) -> str:
        return (f"World(n_envs={self.n_envs}, boxes={self.box_mask.shape[1]}, "
                f"cylinders={self.cylinder_mask.shape[1]}, spheres={self.sphere_mask.shape[1]}, "
                f"flat_seabed={self._has_flat}, heightfield={self._has_hf})")

    # ---- validation -------------------------------------------------------------------------------------

    @staticmethod
    def _points(a, name: str) -> np.ndarray:
        p = np.asarray(a, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"World: {name} must have shape (R, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError(f"World: {name} must be finite")
        return p

    def _env(self, env, n: int):
        """Return an int (every ray in one environment) or an (R,) intp array."""
        e_count = self.n_envs
        if env is None:
            return 0
        if np.ndim(env) == 0:
            if isinstance(env, bool | np.bool_) or not np.issubdtype(np.asarray(env).dtype, np.integer):
                raise ValueError(f"World: env index must be an integer, got {env!r}")
            if not 0 <= int(env) < e_count:
                raise ValueError(f"World: env index out of range [0, {e_count}), got {int(env)}")
            return int(env)
        e = np.asarray(env)
        if e.shape != (n,):
            raise ValueError(f"World: env must have shape ({n},) matching the rays/points, got {e.shape}")
        if not np.issubdtype(e.dtype, np.integer):
            raise ValueError(f"World: env indices must be integers, got dtype {e.dtype}")
        if n and (e.min() < 0 or e.max() >= e_count):
            raise ValueError(
                f"World: env index out of range [0, {e_count}), got min={e.min()}, max={e.max()}"
            )
        if e_count == 1:
            return 0
        return e.astype(np.intp, copy=False)

    @staticmethod
    def _g(arr: np.ndarray, env):
        """Per-ray columns of an (M, E) per-env field: (M, 1) for a single env, else (M, R) (a view for a
        slice of consecutive envs)."""
        if isinstance(env, int):
            return arr[:, env : env + 1]
        if isinstance(env, slice):
            return arr[:, env]
        return np.take(arr, env, axis=1)

    # ---- ray casting ------------------------------------------------------------------------------------

    def ray_cast(self, env, origins, directions, max_range, rays_per_origin: int = 1, clearance: bool = False):
        """Distance along each ray to the first solid surface.

        Parameters
        ----------
        env : int array (R,), int or None
            Environment index of each ray (scalar / None: all rays in that env / env 0).
        origins : array (R, 3)
            Ray origins, m, finite.
        directions : array (R, 3)
            Unit direction vectors (``| |d| - 1 | <= 1e-6``).
        max_range : float, or array (rays_per_origin,)
            Maximum range, m, > 0: one for every ray, or one for each ray of a run (a vehicle's sonar beams
            and its longer-ranged altimeter). A solid is tested against every ray of a run when its exact
            distance from the run's origin is within the shortest of the ranges, and against the longer rays
            when it is within the longest; each ray's hits beyond its own range read ``inf``.
        rays_per_origin : int
            The rays come in consecutive runs of this many with one origin and one environment (a
            vehicle's sonar beams): the broad phase then tests each run once.
        clearance : bool
            Also return the clearance of each run's origin, equal to ``clearance`` there: the broad phase
            measures the distance from the origin to every solid anyway.

        Returns
        -------
        dist : ndarray (R,)
            Hit distance ``0 <= t <= max_range`` (m; the ray's own range), ``0`` if the origin is inside or
            on a solid, ``np.inf`` where nothing is hit within it.
        clear : ndarray (R // rays_per_origin,), with ``clearance=True`` only
            ``self.clearance(env[::rays_per_origin], origins[::rays_per_origin])``.

        Boxes, cylinders and spheres are tested only where their exact distance from the ray's origin is
        within its range (the others cannot be hit), one (slot, run of rays) pair at a time.
        """
        o = self._points(origins, "origins")
        d = self._points(directions, "directions")
        if d.shape != o.shape:
            raise ValueError(f"World: directions shape {d.shape} must match origins shape {o.shape}")
        norm = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])  # (R,)
        if d.shape[0] and np.abs(norm - 1.0).max() > UNIT_TOL:
            bad = int(np.argmax(np.abs(norm - 1.0)))
            raise ValueError(f"World: directions must be unit vectors (within {UNIT_TOL:g}), "
                             f"ray {bad} has norm {norm[bad]:.9g}")
        n = o.shape[0]
        env = self._env(env, n)
        k = self._runs(rays_per_origin, env, o)
        ranges = self._ranges(max_range, k)  # (k,)
        best = np.full(n, np.inf)  # (R,)
        og, eg = o[::k], (env if isinstance(env, int) else env[::k])  # (G, 3): each run's origin and env
        clear = np.full(len(og), np.inf)  # (G,)
        if n == 0:
            return (best, clear) if clearance else best

        analytic = self.box_mask.shape[1] or self.cylinder_mask.shape[1] or self.sphere_mask.shape[1]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if analytic:
                dg = d.reshape(-1, k, 3)  # (G, k, 3)
                per = max(1, 4 * CHUNK // k)  # runs per block: 4 CHUNK rays
                for s in range(0, len(og), per):
                    sl = slice(s, s + per)
                    e = eg if isinstance(eg, int) else _span(eg[sl])
                    hits, clear[sl] = self._ray_analytic(e, og[sl], dg[sl], ranges)
                    best[s * k:(s + per) * k] = hits.ravel()
            if self._has_flat:
                np.minimum(best, self._ray_flat(env, o, d), out=best)
            if self._has_hf:
                for s in range(0, n, HF_CHUNK):
                    sl = slice(s, s + HF_CHUNK)
                    e = env if isinstance(env, int) else env[sl]
                    np.minimum(best[sl], self._ray_hf(e, o[sl], d[sl], float(ranges.max())), out=best[sl])
        runs = best.reshape(-1, k)  # a view
        runs[runs > ranges] = np.inf
        return (best, self._with_seabed(clear, eg, og)) if clearance else best

    @staticmethod
    def _runs(k, env, o) -> int:
        """``rays_per_origin`` checked against the rays: a whole number of runs, each of one origin and env."""
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"World: rays_per_origin must be an integer >= 1, got {k!r}")
        k = int(k)
        if k == 1:
            return 1
        if len(o) % k:
            raise ValueError(f"World: {len(o)} rays are not whole runs of rays_per_origin={k}")
        same_env = isinstance(env, int) or bool((env.reshape(-1, k) == env[::k, None]).all())
        if not (same_env and (o.reshape(-1, k, 3) == o[::k, None]).all()):
            raise ValueError(f"World: the rays of each run of rays_per_origin={k} must share one origin and env")
        return k

    @staticmethod
    def _ranges(max_range, k: int) -> np.ndarray:
        """``max_range`` checked: (k,) finite ranges > 0, one per ray of a run."""
        r = np.asarray(max_range, dtype=float) if not isinstance(max_range, bool) else np.asarray(np.nan)
        if r.ndim == 0:
            if not (r > 0 and math.isfinite(r)):
                raise ValueError(f"World: max_range must be a finite float > 0, got {max_range}")
            return np.full(k, float(r))
        if r.shape != (k,):
            raise ValueError(f"World: max_range must be a float or one range per ray of a run, shape ({k},); "
                             f"got shape {r.shape}")
        if not (np.isfinite(r) & (r > 0)).all():
            raise ValueError(f"World: every max_range must be a finite float > 0, got {r.tolist()}")
        return r

    def _ray_analytic(self, env, og, dg, ranges):
        """First hit (G, k) over boxes, cylinders and spheres of runs of k rays with origins ``og`` (G, 3),
        directions ``dg`` (G, k, 3) and ranges ``ranges`` (k,), in environments ``env`` (int, (G,) or a slice of
        consecutive envs), and the signed distance (G,) from each origin to the nearest of those solids."""
        best = np.full(dg.shape[:2], np.inf)  # (G, k)
        nearest = np.full(len(og), np.inf)  # (G,)
        short, reach = float(ranges.min()) + 1e-6, float(ranges.max()) + 1e-6
        longer = np.flatnonzero(ranges > ranges.min())  # the rays that reach beyond the shortest range
        for fields, kernel, distance, table in self._solids.values():
            if not fields[0].shape[0]:
                continue
            # the broad phase: only the solids within a ray's range of the run's origin (their exact distance, a
            # micrometre of slack for rounding) can be hit by it
            gap = distance(og.T[:, None, :], [self._g(f, env) for f in fields])  # (M, G)
            np.minimum(nearest, gap.min(axis=0), out=nearest)
            self._narrow(best, kernel, table, env, og, dg, gap <= short)
            if longer.size:  # the solids beyond the shortest range: only the longer rays
                part = best[:, longer]
                self._narrow(part, kernel, table, env, og, dg[:, longer], (gap > short) & (gap <= reach))
                best[:, longer] = part
        return best, nearest

    def _narrow(self, best, kernel, table, env, og, dg, near) -> None:
        """best (G, k) lowered to the entries of each run's k rays into the solids of the (M, G) mask ``near``."""
        run, slot = np.nonzero(near.T)  # sorted by run
        if run.size:
            t = kernel(og[run].T[..., None], np.moveaxis(dg[run], -1, 0),
                       self._pair_fields(table, env, run, slot, (-1, 1)))  # (P, k): each pair's k rays
            _min_into(best, run, t)

    def _pair_fields(self, table, env, rows, slot, shape=(-1,)):
        """The stacked (F, M * E) fields of a kind at the (slot, env of the ray / point) of every pair,
        (F, *shape)."""
        flat = slot * self.n_envs + _pair_env(env, rows)
        return np.take(table, flat, axis=1).reshape(len(table), *shape)

    @staticmethod
    def _slab(o_k, d_k, lo, hi):
        """Entry / exit parameters (P, k) of the slabs ``lo <= p_k <= hi``: one slab and origin component
        per pair (``o_k``, ``lo``, ``hi`` (P, 1)), the pair's k ray components ``d_k`` (P, k).

        A parallel ray (d_k = 0, 1 / d_k = +-inf) gets (-inf, +inf) inside the slab and an empty or
        infinitely far interval outside it; only an origin exactly on a face, where 0 * inf is NaN, needs
        its parallel rays set by hand (inside, as the face belongs to the slab)."""
        inv = 1.0 / d_k
        t1 = (lo - o_k) * inv
        t2 = (hi - o_k) * inv
        near = np.minimum(t1, t2)
        far = np.maximum(t1, t2, out=t1)
        on = np.flatnonzero((lo[:, 0] == o_k[:, 0]) | (hi[:, 0] == o_k[:, 0]))
        if on.size:
            par = d_k[on] == 0
            near[on] = np.where(par, -np.inf, near[on])
            far[on] = np.where(par, np.inf, far[on])
        return near, far

    @staticmethod
    def _entry(near, far):
        """Non-negative entry of each (solid, ray) pair into a convex solid; ``inf`` if it misses.

        A NaN interval (negative discriminant) compares false and so counts as a miss.
        """
        t = np.maximum(near, 0.0, out=near)
        return np.where(t <= far, t, np.inf)

    def _ray_boxes(self, oc, dc, f):
        """Entries (P, k) into boxes; ray origins ``oc`` (3, P, 1), directions ``dc`` (3, P, k), fields (P, 1)."""
        tn = tf = None
        for k in range(3):
            near, far = self._slab(oc[k], dc[k], f[k], f[k + 3])
            tn = near if tn is None else np.maximum(tn, near, out=tn)
            tf = far if tf is None else np.minimum(tf, far, out=tf)
        return self._entry(tn, tf)

    def _ray_cylinders(self, oc, dc, f):
        cx, cy, r, z0, z1 = f  # (P, 1)
        px = oc[0] - cx  # (P, 1)
        py = oc[1] - cy
        a = dc[0] * dc[0] + dc[1] * dc[1]  # (P, k)
        vert = a == 0
        any_vert = bool(vert.any())
        inv_a = 1.0 / (a + vert) if any_vert else 1.0 / a  # vertical rays are fixed below
        b = px * dc[0] + py * dc[1]  # (P, k)
        c = px * px + py * py - r * r  # (P, 1)
        sq = np.sqrt(b * b - a * c)  # (P, k); NaN (a miss) where the discriminant is negative
        # The solid is the intersection of the infinite cylinder with the z slab: both intervals are convex.
        near = (-b - sq) * inv_a
        far = (sq - b) * inv_a
        if any_vert:
            inside = c <= 0
            near = np.where(vert, np.where(inside, -np.inf, np.inf), near)
            far = np.where(vert, np.where(inside, np.inf, -np.inf), far)
        zn, zf = self._slab(oc[2], dc[2], z0, z1)
        np.maximum(near, zn, out=near)
        np.minimum(far, zf, out=far)
        return self._entry(near, far)

    def _ray_spheres(self, oc, dc, f):
        cx, cy, cz, r = f  # (P, 1)
        px = oc[0] - cx  # (P, 1)
        py = oc[1] - cy
        pz = oc[2] - cz
        b = px * dc[0] + py * dc[1] + pz * dc[2]  # (P, k)
        c = px * px + py * py + pz * pz - r * r  # (P, 1)
        sq = np.sqrt(b * b - c)  # (P, k); NaN (a miss) where the discriminant is negative
        return self._entry(-b - sq, sq - b)

    def _ray_flat(self, env, o, d):
        zb = self.seabed_z[env]  # scalar or (R,)
        oz, dz = o[:, 2], d[:, 2]
        down = dz < 0
        t = (zb - oz) / np.where(down, dz, -1.0)  # (R,); -inf seabed gives +inf
        t = np.where(down, t, np.inf)
        return np.where(oz <= zb, 0.0, t)

    def _hf_height(self, env, x, y):
        """Height-field height for rays of environments ``env`` ((R,) array or int) at (x, y)."""
        p = self.hf_params[env]  # (R, 4) or (4,)
        s = self.hf_shape[env]
        nx, ny = s[..., 0], s[..., 1]
        _, ny_max, nx_max = self.hf_heights.shape
        base = np.asarray(env) * (ny_max * nx_max)  # env's first cell in the padded flat array
        x0, y0, dx, dy = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
        return _bilinear(self._hf_flat, base, nx_max, nx, ny, x0, y0, dx, dy, x, y)

    def _ray_hf(self, env, o, d, max_range):
        n = o.shape[0]
        out = np.full(n, np.inf)
        env_r = np.broadcast_to(np.asarray(env, dtype=np.intp), (n,))  # (R,)
        hmax = self._hf_max[env_r]  # (R,), -inf without height field
        oz, dz = o[:, 2], d[:, 2]
        # Only the part of the ray at or below the highest terrain point can hit; skip the rest.
        with np.errstate(divide="ignore", invalid="ignore"):
            t_down = np.where(dz < 0, (hmax - oz) / np.where(dz < 0, dz, -1.0), np.inf)  # (R,)
            t_in = np.where(oz > hmax, t_down, 0.0)
            t_out = np.where(dz > 0, (hmax - oz) / np.where(dz > 0, dz, 1.0), max_range)
        t_out = np.minimum(t_out, max_range)
        cand = np.flatnonzero(self.hf_mask[env_r] & (t_in <= t_out))
        if cand.size == 0:
            return out
        oc, dc, ec = o[cand], d[cand], env_r[cand]  # (C, 3), (C, 3), (C,)
        t0, t1 = t_in[cand], t_out[cand]  # (C,)
        step = self._hf_step[ec]  # (C,)

        def f(rows, t):  # height of the ray point above the terrain, m
            p = oc[rows] + t[:, None] * dc[rows]  # (A, 3)
            return p[:, 2] - self._hf_height(ec[rows], p[:, 0], p[:, 1])

        rows = np.arange(cand.size)
        below0 = f(rows, t0) <= 0
        out[cand[below0]] = t0[below0]
        rows = rows[~below0]
        if rows.size == 0:
            return out
        # march in chunks of HF_MARCH_CHUNK samples per call: the rays still above the terrain go on
        lo_l, hi_l, row_l = [], [], []
        t_prev = t0[rows]
        while rows.size:
            ts = np.minimum(t_prev[:, None] + step[rows, None] * np.arange(1, HF_MARCH_CHUNK + 1), t1[rows, None])
            below = (f(np.repeat(rows, HF_MARCH_CHUNK), ts.reshape(-1)) <= 0).reshape(rows.size, HF_MARCH_CHUNK)
            hit = below.any(axis=1)
            k = np.argmax(below, axis=1)[hit]  # the first sample at or below the terrain
            before = np.concatenate([t_prev[:, None], ts[:, :-1]], axis=1)[hit]  # the sample before it: above
            row_l.append(rows[hit])
            hi_l.append(ts[hit][np.arange(k.size), k])
            lo_l.append(before[np.arange(k.size), k])
            go = ~hit & (ts[:, -1] < t1[rows])
            rows, t_prev = rows[go], ts[go, -1]
        rows = np.concatenate(row_l)
        if rows.size:
            lo, hi = _bisect(f, rows, np.concatenate(lo_l), np.concatenate(hi_l))  # regula falsi stalls on
            out[cand[rows]] = 0.5 * (lo + hi)  # the kinks of clamped bilinear terrain
        return out

    # ---- distance queries -------------------------------------------------------------------------------

    def clearance(self, env, points) -> np.ndarray:
        """Signed distance (m) from each point to the nearest solid surface of its environment.

        Exact Euclidean for boxes, finite cylinders and spheres; for the seabed the vertical altitude
        ``z - height(x, y)`` is used, an upper bound of the true distance that is exact for a flat seabed.

        Parameters
        ----------
        env : int array (R,), int or None
            Environment index of each point.
        points : array (R, 3)
            Query points, m, finite.

        Returns
        -------
        d : ndarray (R,)
            Signed distance, m: negative inside a solid, ``+inf`` if the environment is empty.
        """
        p = self._points(points, "points")
        n = p.shape[0]
        env = self._env(env, n)
        best = np.full(n, np.inf)  # (R,)
        if n == 0:
            return best
        pt = np.ascontiguousarray(p.T)  # (3, R)
        with np.errstate(over="ignore"):
            for s in range(0, n, CHUNK):
                sl = slice(s, s + CHUNK)
                best[sl] = self._clearance_solids(env if isinstance(env, int) else _span(env[sl]), pt[:, sl])
        return self._with_seabed(best, env, p)

    def _with_seabed(self, solids, env, p):
        """The clearance (R,) of points ``p`` (R, 3): their distance to the solids (padding sentinels read
        ``inf``), lowered to their altitude above the seabed."""
        solids[solids > 0.5 * PAD_FAR] = np.inf  # only padding sentinels are that far
        if self._has_flat or self._has_hf:
            np.minimum(solids, self._altitude(env, p), out=solids)
        return solids

    def _clearance_solids(self, env, pc):
        """Signed distance (R,) to boxes, cylinders and spheres; ``pc`` is (3, R).

        Broad phase: every slot's centre lies inside its solid, so the distance to the nearest centre U
        bounds the answer from above, and a slot whose bounding sphere is farther than U (a micrometre of
        slack for rounding) cannot be the nearest; only the others are measured, one (slot, point) pair
        at a time."""
        n = pc.shape[1]
        best = np.full(n, np.inf)  # (R,)
        kinds = [kind for kind, (fields, *_) in self._solids.items() if fields[0].shape[0]]
        gaps = {}
        upper2 = np.full(n, np.inf)  # squared distance to the nearest centre
        for kind in kinds:
            cx, cy, cz, radius = (self._g(a, env) for a in self._bounds[kind])  # (M, R|1)
            gap2 = np.square(pc[0] - cx) + np.square(pc[1] - cy) + np.square(pc[2] - cz)  # (M, R)
            gaps[kind] = gap2, radius
            np.minimum(upper2, gap2.min(axis=0), out=upper2)
        upper = np.sqrt(upper2) + 1e-6
        for kind in kinds:
            _, _, distance, table = self._solids[kind]
            gap2, radius = gaps[kind]
            point, slot = np.nonzero((gap2 <= np.square(upper + radius)).T)  # sorted by point
            if point.size:
                _min_into(best, point, distance(pc[:, point], self._pair_fields(table, env, point, slot)))
        return best

    @staticmethod
    def _box_distance(pc, f):
        out2 = qmax = None
        for k in range(3):
            q = np.maximum(f[k] - pc[k], pc[k] - f[k + 3])
            qmax = q.copy() if qmax is None else np.maximum(qmax, q, out=qmax)
            np.maximum(q, 0.0, out=q)
            out2 = q * q if out2 is None else out2 + q * q
        return np.sqrt(out2) + np.minimum(qmax, 0.0)

    @staticmethod
    def _cylinder_distance(pc, f):
        cx, cy, r, z0, z1 = f
        qr = np.hypot(pc[0] - cx, pc[1] - cy) - r
        qz = np.maximum(z0 - pc[2], pc[2] - z1)
        outside = np.hypot(np.maximum(qr, 0.0), np.maximum(qz, 0.0))
        return outside + np.minimum(np.maximum(qr, qz), 0.0)

    @staticmethod
    def _sphere_distance(pc, f):
        cx, cy, cz, r = f
        return np.sqrt((pc[0] - cx) ** 2 + (pc[1] - cy) ** 2 + (pc[2] - cz) ** 2) - r

    def altitude(self, env, points) -> np.ndarray:
        """Vertical height (m) of each point above its environment's seabed.

        Parameters
        ----------
        env : int array (R,), int or None
            Environment index of each point.
        points : array (R, 3)
            Query points, m, finite.

        Returns
        -------
        alt : ndarray (R,)
            ``z - height(x, y)`` (negative below the seabed), ``+inf`` where there is no seabed.
        """
        p = self._points(points, "points")
        env = self._env(env, p.shape[0])
        if p.shape[0] == 0:
            return np.full(0, np.inf)
        return self._altitude(env, p)

    def _altitude(self, env, p):
        n = p.shape[0]
        alt = np.full(n, np.inf)  # (R,)
        if self._has_flat:
            alt = p[:, 2] - self.seabed_z[env]  # (R,); -inf seabed gives +inf
        if self._has_hf:
            if isinstance(env, int):
                if self.hf_mask[env]:
                    alt = p[:, 2] - self._hf_height(env, p[:, 0], p[:, 1])
            else:
                sel = np.flatnonzero(self.hf_mask[env])
                if sel.size:
                    alt[sel] = p[sel, 2] - self._hf_height(env[sel], p[sel, 0], p[sel, 1])
        return alt
