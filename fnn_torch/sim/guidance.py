"""Target course distance and angles: S_t, theta_St (eq. 2-3), T_H (eq. 4) and the vertical target angle T_V.

Degrees at this edge, as in the paper and the controller contract; positive T_H = target to the left,
positive T_V = target above the nose.
"""

from __future__ import annotations

import numpy as np

from fnn_torch import contract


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
