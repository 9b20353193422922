"""The paper's obstacle-avoidance sonar layout (Fig. 1; the beam angle theta is assumed), its faults, and the
eq. (1) plane-shape analysis.

=======  ==============  ==================================================================
index    name            beam (body frame)
=======  ==============  ==================================================================
0        S1 front-left   forward axis turned by the side angle theta towards the left
1        S2 front-right  forward axis turned by theta towards the right
2        S3 forward      forward axis
3        S4 forward-up   forward axis turned by theta towards the body's up
4        S5 forward-down forward axis turned by theta towards the body's down
--       altimeter       straight down along the body's down axis (returned separately)
=======  ==============  ==================================================================

Readings are ranges in metres in [0, D]; no echo reads D (the sonar range).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from fnn_torch.spec import SONAR_NAMES as SONAR_NAMES  # re-exported: the layout lives in spec
from fnn_torch.spec import SonarConfig


def body_axes(heading, pitch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, left and up unit vectors of the body, each (N, 3), for heading/pitch in radians (no roll)."""
    heading = np.asarray(heading, dtype=float)
    pitch = np.asarray(pitch, dtype=float)
    ch, sh, cp, sp = np.cos(heading), np.sin(heading), np.cos(pitch), np.sin(pitch)
    forward = np.stack([cp * ch, cp * sh, sp], axis=-1)
    left = np.stack([-sh, ch, np.zeros_like(sh)], axis=-1)
    up = np.stack([-sp * ch, -sp * sh, cp], axis=-1)
    return forward, left, up


def beam_body_vectors(side_angle_deg: float) -> np.ndarray:
    """(5, 3) unit vectors of S1..S5 in the body frame (forward, left, up): the layout table above."""
    c, s = np.cos(np.deg2rad(side_angle_deg)), np.sin(np.deg2rad(side_angle_deg))
    return np.array([[c, s, 0.0], [c, -s, 0.0], [1.0, 0.0, 0.0], [c, 0.0, s], [c, 0.0, -s]])


def beam_directions(heading, pitch, side_angle_deg: float) -> np.ndarray:
    """Unit vectors of S1..S5 and the altimeter (body down), (N, 6, 3), in the world frame.

    Each beam is ``beam_body_vectors`` in the body axes: c forward +- s left (S1, S2), forward (S3),
    c forward +- s up (S4, S5), with c, s the cosine and sine of the side angle."""
    forward, left, up = body_axes(heading, pitch)
    c, s = np.cos(np.deg2rad(side_angle_deg)), np.sin(np.deg2rad(side_angle_deg))
    cf, sl, su = c * forward, s * left, s * up
    out = np.empty((*forward.shape[:-1], 6, 3))
    out[..., 0, :] = cf + sl
    out[..., 1, :] = cf - sl
    out[..., 2, :] = forward
    out[..., 3, :] = cf + su
    out[..., 4, :] = cf - su
    np.negative(up, out=out[..., 5, :])
    return out


def _cone(axes: np.ndarray, half_angle_deg: float, n_rays: int) -> np.ndarray:
    """(..., n_rays, 3): the axis and (n_rays - 1) rays evenly spaced on the rim of a cone around it."""
    if n_rays == 1 or half_angle_deg == 0:
        return axes[..., None, :]
    # any vector not parallel to the axis gives a perpendicular basis (u, v) of the rim
    helper = np.where(np.abs(axes[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    u = np.cross(axes, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(axes, u)
    phi = 2 * np.pi * np.arange(n_rays - 1) / (n_rays - 1)  # (K-1,)
    a = np.deg2rad(half_angle_deg)
    rim = (np.cos(a) * axes[..., None, :]
           + np.sin(a) * (np.cos(phi)[:, None] * u[..., None, :] + np.sin(phi)[:, None] * v[..., None, :]))
    return np.concatenate([axes[..., None, :], rim], axis=-2)


def read_sonars(world, env, pos, heading, pitch, cfg: SonarConfig, rng: np.random.Generator | None = None,
                clearance: bool = False):
    """Readings of the five sonars and the altimeter for N vehicles.

    Parameters
    ----------
    world : fnn_torch.sim.world.World
    env : int array (N,)
        Environment of each vehicle in ``world``.
    pos : array (N, 3), metres
    heading, pitch : arrays (N,), radians
    cfg : SonarConfig
    rng : numpy Generator, required when ``cfg`` has noise, dropouts or spurious echoes
    clearance : also return each vehicle's clearance, ``world.clearance(env, pos)`` (the ray cast measures it)

    Returns
    -------
    sonar : (N, 5) ranges in metres in [0, D], order S1..S5; no echo reads D
    altitude : (N,) altimeter range in metres in [0, altimeter_range_m]; no echo reads altimeter_range_m
    clear : (N,) m, with ``clearance=True`` only
    """
    pos = np.asarray(pos, dtype=float)
    n = len(pos)
    env = np.broadcast_to(np.asarray(env, dtype=np.intp), (n,))
    dirs = _cone(beam_directions(heading, pitch, cfg.side_angle_deg), cfg.cone_half_angle_deg, cfg.cone_rays)
    k = dirs.shape[2]  # (N, 6, K, 3)
    ranges = np.repeat([cfg.range_m] * 5 + [cfg.altimeter_range_m], k)  # each beam's rays, then the altimeter's
    cast = world.ray_cast(np.repeat(env, 6 * k), np.repeat(pos, 6 * k, axis=0), dirs.reshape(-1, 3), ranges,
                          rays_per_origin=6 * k, clearance=clearance)
    hits, clear = cast if clearance else (cast, None)
    hits = hits.reshape(n, 6, k).min(axis=2)  # (N, 6)
    sonar = np.minimum(hits[:, :5], cfg.range_m)
    altitude = np.minimum(hits[:, 5], cfg.altimeter_range_m)
    if cfg.noisy:
        if rng is None:
            raise ValueError("read_sonars: a random generator is required when the sonar config has faults")
        sonar = apply_faults(sonar, cfg.range_m, rng, cfg.noise_std_m, cfg.dropout_prob, cfg.spurious_prob,
                             cfg.spurious_max_m, cfg.noise_without_echo)
    return (sonar, altitude, clear) if clearance else (sonar, altitude)


def apply_faults(sonar: np.ndarray, range_m: float, rng: np.random.Generator, noise_std_m=0.0,
                 dropout_prob=0.0, spurious_prob=0.0, spurious_max_m: float = 20.0,
                 noise_without_echo: bool = False) -> np.ndarray:
    """Gaussian noise (clipped to [0, D]), then spurious short echoes, then dropouts (which read D).

    ``noise_std_m``, ``dropout_prob`` and ``spurious_prob`` are scalars or (N,) arrays, one per vehicle.
    The noise moves echoes only: a reading of D (no echo) stays D. ``noise_without_echo=True`` moves it too
    (D + noise, clipped to D: a phantom echo just inside the range). The draws are the same either way, so
    the other faults fall on the same readings.
    """
    n = len(sonar)
    noise, dropout, spurious = (np.broadcast_to(np.asarray(v, dtype=float), (n,))[:, None]
                                for v in (noise_std_m, dropout_prob, spurious_prob))
    noisy = sonar + noise * rng.standard_normal(sonar.shape)
    out = np.clip(noisy if noise_without_echo else np.where(sonar < range_m, noisy, sonar), 0.0, range_m)
    short = rng.random(sonar.shape) < spurious
    out = np.where(short, np.minimum(out, rng.uniform(0.0, spurious_max_m, sonar.shape)), out)
    return np.where(rng.random(sonar.shape) < dropout, range_m, out)


class Shape(IntEnum):
    """Outcome of the eq. (1) analysis of three sonars in one plane."""

    NONE = 0  # fewer than two echoes: nothing to analyse
    PLANAR = 1  # a face square to the course: d_side cos(theta) = d_centre + d0 (eq. 1) on each side that echoes
    SLOPE = 2  # a plane face oblique to the course
    CONCAVE = 3  # the centre recedes behind the line through the side echoes (a corner, a bay)
    CONVEX = 4  # the centre stands out in front of that line (a corner pointing at the vehicle, a pillar)
    PARTIAL = 5  # an echo on one side only that eq. (1) does not square with the centre: extent unknown


def shape_name(code) -> str:
    """``Shape`` code as a word for tables ("planar", ...); "-" for -1 (nothing analysed)."""
    return Shape(int(code)).name.lower() if int(code) >= 0 else "-"


def plane_shape(d_a, d_centre, d_b, theta_deg: float = 30.0, d0: float = 0.0, range_m: float = 50.0,
                tol: float = 0.5):
    """Classify the obstacle seen by three sonars in one plane (eq. 1 and its extension to both sides).

    The side sonars (ranges ``d_a`` on one side, ``d_b`` on the other, at angle theta from the axis) sit
    ``d0`` metres behind the centre sonar (range ``d_centre``) along the axis. With echo points
    A = (d_a cos theta, d_a sin theta), B = (d_b cos theta, -d_b sin theta), C = (d0 + d_centre, 0):
    eq. (1) d_a cos theta = d_centre + d0 says A and C lie on a face square to the axis. With the centre
    and one side echoing (the paper's own case: front-left and forward, no right echo) eq. (1) within
    ``tol`` is PLANAR, anything else PARTIAL. With all three, the signed deviation of C from the line AB
    along the axis separates planar (|dev| <= tol), concave (C behind the line) and convex (C in front of
    it); a planar face with |A_x - B_x| > tol is a slope.

    Returns
    -------
    shape : int array of ``Shape`` codes, broadcast shape of the inputs
    slope_deg : angle of the face AB to the square-on direction, degrees, positive when side ``a`` is
        farther (the face recedes towards side a); NaN where undefined
    """
    d_a, d_centre, d_b = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (d_a, d_centre, d_b)))
    th = np.deg2rad(theta_deg)
    echo = np.stack([d_a, d_centre, d_b]) < range_m  # (3, ...)
    ax, ay = d_a * np.cos(th), d_a * np.sin(th)
    bx, by = d_b * np.cos(th), -d_b * np.sin(th)
    cx = d0 + d_centre
    with np.errstate(divide="ignore", invalid="ignore"):
        line_x = ax + (bx - ax) * ay / (ay - by)  # where AB crosses the axis
        slope = np.rad2deg(np.arctan2(ax - bx, ay - by))
    dev = cx - line_x
    one_side = echo[1] & (echo[0] ^ echo[2])  # the centre and exactly one side
    side_x = np.where(echo[0], ax, bx)
    square = np.abs(side_x - cx) <= tol  # eq. (1) on the side that echoes
    shape = np.select(
        [echo.sum(axis=0) < 2, one_side & square, ~(echo[0] & echo[2]), dev > tol, dev < -tol,
         np.abs(ax - bx) <= tol],
        [Shape.NONE, Shape.PLANAR, Shape.PARTIAL, Shape.CONCAVE, Shape.CONVEX, Shape.PLANAR],
        default=Shape.SLOPE,
    ).astype(int)
    slope = np.where(one_side & square, 0.0, slope)
    slope = np.where((shape == Shape.PLANAR) | (shape == Shape.SLOPE), slope, np.nan)
    return shape, slope
