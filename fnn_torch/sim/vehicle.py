"""AUV kinematics per control period, with speed, acceleration, turn-rate and pitch limits.

The limit distance S_c(V) = R(V) + l is eq. (7) taken with equality. The paper calls R "the maximum
turning radius at speed V"; the code takes the smallest radius the vehicle can fly at V, R = V / omega_max
(the radius of its tightest turn), which is what bounds the room an avoiding turn needs.

State (arrays batched over N vehicles):

=========  =====  =====================  ==================================================
field      shape  unit                   meaning
=========  =====  =====================  ==================================================
pos        (N,3)  m                      x, y horizontal, z up
heading    (N,)   rad                    0 along +x, counter-clockwise positive, in (-pi, pi]
pitch      (N,)   rad                    0 horizontal, nose up positive, |pitch| <= max_pitch
speed      (N,)   m/s                    0 <= speed <= max_speed
=========  =====  =====================  ==================================================

Command (N,3): H = heading change over the period (deg), P = pitch change (deg), V = commanded speed (m/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fnn_torch import contract
from fnn_torch.spec import PLANES, VehicleParams


def turning_radius(speed, params: VehicleParams) -> np.ndarray:
    """Smallest turning radius R(V) = V / omega_max at speed V (m/s), omega_max the heading-rate limit."""
    omega = np.deg2rad(params.max_heading_rate_dps)  # rad/s
    return np.asarray(speed, dtype=float) / omega


def limit_distance(speed, params: VehicleParams) -> np.ndarray:
    """Limit distance for avoidance S_c(V) = R(V) + l (eq. 7, taken with equality), metres."""
    return contract.limit_distance(np.asarray(speed, dtype=float), params.max_heading_rate_dps, params.length_m)


@dataclass
class VehicleState:
    """Batched vehicle state; see the module docstring for units."""

    pos: np.ndarray  # (N, 3) m
    heading: np.ndarray  # (N,) rad
    pitch: np.ndarray  # (N,) rad
    speed: np.ndarray  # (N,) m/s

    @classmethod
    def create(cls, pos, heading=0.0, pitch=0.0, speed=0.0) -> VehicleState:
        pos = np.array(pos, dtype=float).reshape(-1, 3)
        n = len(pos)
        return cls(
            pos=pos,
            heading=np.broadcast_to(np.asarray(heading, dtype=float), (n,)).copy(),
            pitch=np.broadcast_to(np.asarray(pitch, dtype=float), (n,)).copy(),
            speed=np.broadcast_to(np.asarray(speed, dtype=float), (n,)).copy(),
        )

    def __len__(self) -> int:
        return len(self.pos)

    def copy(self) -> VehicleState:
        return VehicleState(self.pos.copy(), self.heading.copy(), self.pitch.copy(), self.speed.copy())

    def forward(self) -> np.ndarray:
        """Unit vector along the nose, (N, 3)."""
        return direction(self.heading, self.pitch)


def direction(heading, pitch) -> np.ndarray:
    """Unit vector (cos p cos h, cos p sin h, sin p) for heading h and pitch p in radians, (..., 3)."""
    cp = np.cos(pitch)
    return np.stack([cp * np.cos(heading), cp * np.sin(heading), np.sin(pitch)], axis=-1)


def wrap_angle(a):
    """Wrap radians into (-pi, pi], the contract's convention (``contract.wrap``)."""
    return contract.wrap(np.asarray(a, dtype=float), np.pi)


def plane_codes(plane, n: int) -> np.ndarray:
    """Plane of motion per vehicle as integer codes (index into PLANES), from a name, N names or N codes."""
    if np.issubdtype(np.asarray(plane).dtype, np.integer):
        return np.asarray(plane)
    names = np.broadcast_to(np.asarray(plane), (n,))
    bad = sorted(set(names.tolist()) - set(PLANES))
    if bad:
        raise ValueError(f"plane must be one of {PLANES}, got {bad[0]!r}")
    return np.array([PLANES.index(p) for p in names], dtype=np.intp)


def command_columns(command, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H, P (deg) and V (m/s) of a command (n, 3), each (n,); a non-finite H or P reads 0 (the course is held)
    and a non-finite V reads 0 (a broken speed command stops the vehicle). A wrong shape is refused."""
    command = np.asarray(command, dtype=float)
    if command.shape != (n, 3):
        raise ValueError(f"command must have shape ({n}, 3) (H deg, P deg, V m/s), got {command.shape}")
    return tuple(np.where(np.isfinite(c), c, 0.0) for c in command.T)


def substeps(dt_s: float, substep_s: float) -> tuple[int, float]:
    """How many sub-steps of at most ``substep_s`` fill the control period ``dt_s``, and their length."""
    n = max(int(np.ceil(dt_s / substep_s - 1e-9)), 1)
    return n, dt_s / n


def step(state: VehicleState, command, params: VehicleParams, current=None, plane="free",
         hold_heading=None) -> VehicleState:
    """Advance every vehicle by one control period.

    Parameters
    ----------
    state : VehicleState
        Current state of N vehicles.
    command : array (N, 3)
        H deg, P deg, V m/s. A non-finite H or P is taken as 0 and a non-finite V as a stop (fail safe).
    params : VehicleParams
    current : array (N, 3) or (3,), optional
        Water current in m/s; the vehicle is carried with it (added to the ground velocity).
    plane : {"horizontal", "vertical", "free"} or (N,) of them, or (N,) integer codes into ``PLANES``
        "horizontal" holds pitch at 0 (P ignored); "vertical" holds the heading (H ignored) at
        ``hold_heading`` (N,) radians (default: the current heading).

    Returns
    -------
    VehicleState
        New state: heading += clip(H), pitch = clip(pitch + clip(P)), speed moves towards clip(V)
        within the acceleration limit, then pos += V (cos p cos h, cos p sin h, sin p) dt + current dt
        with the *new* heading, pitch and speed (the order of the ONNX controller contract).
    """
    n = len(state)
    h_cmd, p_cmd, v_cmd = command_columns(command, n)

    dh = np.deg2rad(np.clip(h_cmd, -params.max_heading_change_deg, params.max_heading_change_deg))
    dp = np.deg2rad(np.clip(p_cmd, -params.max_pitch_change_deg, params.max_pitch_change_deg))
    if params.min_steerage_mps > 0:  # no steerage way: below the speed the fins need, no turn and no pitch
        way = state.speed >= params.min_steerage_mps
        dh, dp = np.where(way, dh, 0.0), np.where(way, dp, 0.0)
    max_pitch = np.deg2rad(params.max_pitch_deg)
    codes = plane_codes(plane, n)
    held = state.heading if hold_heading is None else np.broadcast_to(np.asarray(hold_heading, float), (n,))
    heading = np.where(codes == PLANES.index("vertical"), held, wrap_angle(state.heading + dh))
    pitch = np.where(codes == PLANES.index("horizontal"), 0.0,
                     np.clip(state.pitch + dp, -max_pitch, max_pitch))
    dv_max = params.max_accel_mps2 * params.dt_s
    v_target = np.clip(v_cmd, params.min_speed_mps, params.max_speed_mps)
    speed = np.clip(v_target, state.speed - params.braking_mps2 * params.dt_s, state.speed + dv_max)
    speed = np.clip(speed, params.min_speed_mps, params.max_speed_mps)

    velocity = speed[:, None] * direction(heading, pitch)  # (N, 3) m/s
    if current is not None:
        velocity = velocity + np.broadcast_to(np.asarray(current, dtype=float), (n, 3))
    pos = state.pos + velocity * params.dt_s
    return VehicleState(pos=pos, heading=heading, pitch=pitch, speed=speed)
