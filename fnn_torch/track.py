"""Guidance along a track of waypoints: the controller's target angles T_H, T_V. Numpy only.

A track is a polyline p_0 (the start), p_1, ..., p_n (the goal), metres in the world frame (x, y, z up). The
vehicle follows one segment at a time, from p_k to p_{k+1}, and moves on to the next once it is within
``acceptance_m`` of the segment's end, measured along the segment. Both guidance laws steer at an aim point
and give T_H = wrap(course to the aim point - heading) and T_V = elevation of the aim point - pitch, in
degrees (+ = left, + = above the nose), the controller contract's ``target_angle``:

``point``  the aim point is p_{k+1} itself: eq. (2)-(6) of the paper, aimed at the next waypoint (with no
           waypoints between start and goal, the paper's guidance exactly).
``los``    line of sight with a lookahead distance Delta (Fossen, *Handbook of Marine Craft Hydrodynamics and
           Motion Control*, ch. 12): the vehicle is projected onto the segment's line, at along-track s and
           cross-track error e (+ = left of the line), and the aim point lies Delta further along the line,
           so the course is alpha + atan(-e / Delta) for the segment's direction alpha and the elevation
           about gamma + atan(-e_z / Delta) for its slope gamma and the depth error e_z (+ = above the
           line; the aim's horizontal distance is sqrt(Delta^2 + e^2)). After
           avoiding an obstacle the vehicle turns back onto its line and depth instead of flying a new
           straight line to the goal. On the last segment the aim point stops at the goal.

``Track`` holds the segment each vehicle is on, for one vehicle or a batch; the simulator and a program that
embeds the controller (``fnn_torch.runtime.Track``) use the same class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fnn_torch import contract

GUIDANCE = ("point", "los")

# --- the paper's target angles towards a point: eq. (2)-(4) and the vertical target angle ---------------


def wrap_deg(a):
    """Wrap degrees into (-180, 180], the controller contract's convention (``contract.wrap_deg``)."""
    return contract.wrap_deg(np.asarray(a, dtype=float))


def target_course_distance(pos, goal) -> np.ndarray:
    """Eq. (2): horizontal distance S_t from the vehicle (N, 3) to the goal (N, 3) or (3,), metres."""
    d = np.asarray(goal, dtype=float) - np.asarray(pos, dtype=float)
    return np.hypot(d[..., 0], d[..., 1])


def target_course_angle(pos, goal) -> np.ndarray:
    """Eq. (3): target course angle theta_St in degrees, in (-180, 180], case by case as the paper lists.

    dx = X_g - X_t, dy = Y_g - Y_t:
    dx > 0: arctan(dy/dx); dx < 0, dy >= 0: arctan(dy/dx) + 180; dx < 0, dy < 0: arctan(dy/dx) - 180;
    dx = 0: 90 if dy > 0, -90 if dy < 0, 0 if dy = 0 (the vehicle is on the goal).
    """
    d = np.asarray(goal, dtype=float) - np.asarray(pos, dtype=float)
    dx, dy = d[..., 0], d[..., 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        base = np.rad2deg(np.arctan(dy / dx))
    angle = np.select(
        [dx > 0, (dx < 0) & (dy >= 0), dx < 0, dy > 0, dy < 0],
        [base, base + 180.0, base - 180.0, 90.0, -90.0],
        default=0.0,
    )
    return wrap_deg(angle)  # arctan of a tiny negative ratio minus 180 rounds to exactly -180


def horizontal_target_angle(pos, goal, heading_rad) -> np.ndarray:
    """Eq. (4): T_H = theta_St - theta_V wrapped to (-180, 180] degrees; positive = goal to the left."""
    return wrap_deg(target_course_angle(pos, goal) - np.rad2deg(heading_rad))


def target_elevation(pos, goal) -> np.ndarray:
    """Elevation of the goal seen from the vehicle, degrees in [-90, 90] (0 when on the goal)."""
    d = np.asarray(goal, dtype=float) - np.asarray(pos, dtype=float)
    return np.rad2deg(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))


def vertical_target_angle(pos, goal, pitch_rad) -> np.ndarray:
    """T_V = target elevation - current pitch, degrees; positive = goal above the nose."""
    return target_elevation(pos, goal) - np.rad2deg(pitch_rad)


def target_angles(pos, goal, heading_rad, pitch_rad) -> np.ndarray:
    """(N, 2) array of [T_H, T_V] in degrees, the controller's ``target_angle`` input."""
    return np.stack(
        [horizontal_target_angle(pos, goal, heading_rad), vertical_target_angle(pos, goal, pitch_rad)],
        axis=-1,
    )


# --- tracks ---------------------------------------------------------------------------------------------


def polyline(points) -> np.ndarray:
    """Waypoints as a (K, 3) float array, with a clear error for a wrong shape or a non-finite coordinate."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"a track needs at least 2 waypoints of 3 coordinates (x, y, z m), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"track waypoints must be finite, got {p.tolist()}")
    if np.any(np.hypot(*np.diff(p[:, :2], axis=0).T) <= 0.0):
        raise ValueError(f"consecutive track waypoints must differ horizontally, got {p.tolist()}")
    return p


def _check(guidance: str, lookahead_m: float, acceptance_m: float) -> None:
    if guidance not in GUIDANCE:
        raise ValueError(f"guidance must be one of {GUIDANCE}, got {guidance!r}")
    for name, value in (("lookahead_m", lookahead_m), ("acceptance_m", acceptance_m)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ValueError(f"guidance.{name} must be a positive number of metres, got {value!r}")


@dataclass(frozen=True)
class Guidance:
    """How the simulator turns each scenario's track into target angles (configs/guidance/<name>.yaml)."""

    name: str = "point"  # "point" (eq. 2-6 towards the next waypoint, the paper's) or "los" (line of sight)
    lookahead_m: float = 40.0  # los: the aim point's distance ahead along the line, within the sonar range
    acceptance_m: float = 10.0  # a waypoint is passed this far before the end of its segment

    def __post_init__(self) -> None:
        _check(self.name, self.lookahead_m, self.acceptance_m)

    def track(self, tracks) -> Track:
        return Track(tracks, self.name, self.lookahead_m, self.acceptance_m)


class Track:
    """``angles = track(pos, heading_rad, pitch_rad)``: target angles (N, 2) degrees of N vehicles, each on its
    own polyline; ``track.segment`` (N,) is the segment each is on, advanced by every call.

    ``tracks`` is one polyline (K, 3) shared by all vehicles, or a list of N polylines of any lengths. Call
    ``reset()`` before flying the tracks again.
    """

    def __init__(self, tracks, guidance: str = "los", lookahead_m: float = 40.0, acceptance_m: float = 10.0) -> None:
        _check(guidance, lookahead_m, acceptance_m)
        if _is_one_polyline(tracks):
            lines, which = [polyline(tracks)], np.zeros(1, dtype=int)
        else:  # a batch repeats few distinct tracks: each is checked and padded once
            distinct: dict = {}
            which = np.array([distinct.setdefault(_key(t), len(distinct)) for t in tracks], dtype=int)
            lines = [polyline(t) for t in distinct]
        if not lines:
            raise ValueError("Track needs at least one polyline")
        k = max(len(p) for p in lines)
        # padded to one length by repeating the goal; n_seg says how many segments each line has
        padded = np.stack([np.concatenate([p, np.repeat(p[-1:], k - len(p), axis=0)]) for p in lines])
        self.points = padded[which]
        self.n_seg = np.array([len(p) - 1 for p in lines])[which]
        self._straight = bool((self.n_seg == 1).all())  # start -> goal only: nothing to switch
        self.guidance, self.lookahead_m, self.acceptance_m = guidance, float(lookahead_m), float(acceptance_m)
        self.reset()

    def reset(self) -> None:
        self.segment = np.zeros(len(self.points), dtype=int)

    @property
    def on_last_segment(self) -> np.ndarray:
        """(N,) True where a vehicle flies its polyline's last segment, the one that ends at the goal."""
        return self.segment == self.n_seg - 1

    def _segments(self, n: int):
        rows = np.arange(len(self.points)) if len(self.points) == n else np.zeros(n, dtype=int)
        if len(self.points) not in (1, n):
            raise ValueError(f"Track holds {len(self.points)} polylines, but positions of {n} vehicles were given")
        if len(self.segment) != n:
            self.segment = np.broadcast_to(self.segment[:1], (n,)).copy()
        return self.points[rows, self.segment], self.points[rows, self.segment + 1], self.on_last_segment

    def __call__(self, pos, heading_rad, pitch_rad) -> np.ndarray:
        pos = np.atleast_2d(np.asarray(pos, dtype=float))
        if self._straight and self.guidance == "point" and len(self.points) == len(pos):
            return target_angles(pos, self.points[:, 1], heading_rad, pitch_rad)  # eq. 2-6 towards the goal
        a, b, last = self._segments(len(pos))
        s, length = _along(pos, a, b)
        advance = ~last & (s >= length - self.acceptance_m)
        if advance.any():
            self.segment = self.segment + advance
            a, b, last = self._segments(len(pos))
            s, length = _along(pos, a, b)
        aim = b if self.guidance == "point" else _aim_point(a, b, s, length, last, self.lookahead_m)
        return target_angles(pos, aim, heading_rad, pitch_rad)

    def errors(self, pos) -> tuple[np.ndarray, np.ndarray]:
        """Cross-track and depth error (..., N) m of positions (..., N, 3) against each vehicle's whole polyline:
        the horizontal distance to the nearest segment, and the height above (+) or below the line there."""
        pos = np.asarray(pos, dtype=float)[..., None, :]  # (..., N, 1, 3)
        a, ab = self.points[:, :-1], np.diff(self.points, axis=1)  # (N, K-1, 3)
        valid = np.arange(a.shape[1])[None, :] < self.n_seg[:, None]  # (N, K-1); padded segments have no length
        length2 = np.where(valid, ab[..., 0] ** 2 + ab[..., 1] ** 2, 1.0)
        dx, dy = pos[..., 0] - a[..., 0], pos[..., 1] - a[..., 1]  # (..., N, K-1)
        t = np.clip((dx * ab[..., 0] + dy * ab[..., 1]) / length2, 0.0, 1.0)
        cross = np.where(valid, np.hypot(dx - t * ab[..., 0], dy - t * ab[..., 1]), np.inf)
        depth = pos[..., 2] - (a[..., 2] + t * ab[..., 2])
        if cross.shape[-1] == 1:
            return cross[..., 0], depth[..., 0]
        k = cross.argmin(axis=-1)[..., None]
        return np.take_along_axis(cross, k, axis=-1)[..., 0], np.take_along_axis(depth, k, axis=-1)[..., 0]


def _key(track):
    """A hashable form of one polyline (tuples of floats), to find the distinct ones of a batch."""
    try:
        return tuple(tuple(float(c) for c in p) for p in track)
    except (TypeError, ValueError):
        raise ValueError(f"track waypoints must be sequences of 3 numbers (x, y, z m), got {track!r}") from None


def _is_one_polyline(tracks) -> bool:
    try:
        return np.asarray(tracks, dtype=float).ndim <= 2
    except ValueError:  # ragged: polylines of different lengths
        return False


def _along(pos, a, b):
    """Along-track distance s of ``pos`` on the horizontal line a -> b, and the segment's horizontal length."""
    u = b[:, :2] - a[:, :2]
    length = np.hypot(u[:, 0], u[:, 1])
    r = pos[:, :2] - a[:, :2]
    return (r[:, 0] * u[:, 0] + r[:, 1] * u[:, 1]) / length, length


def _aim_point(a, b, s, length, last, lookahead_m):
    """The line-of-sight aim point: ``lookahead_m`` past the vehicle's projection along a -> b (the line's
    height follows its slope), never past b on the last segment."""
    ahead = s + lookahead_m
    ahead = np.where(last, np.minimum(ahead, length), ahead)
    return a + (ahead / length)[:, None] * (b - a)
