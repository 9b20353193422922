"""Reference controllers with the closed-loop signature: straight-to-goal, potential field, privileged teacher.

- ``StraightToGoal``: pure pursuit of the goal at full speed; it ignores the sonars and must collide.
- ``PotentialField``: Khatib's artificial potential field (Khatib 1986) on the same five sonars.
- ``Teacher``: a privileged look-ahead planner that sees the true geometry (a grid cost-to-go in the
  plane of motion) and acts only once the way to the goal is blocked within sonar range, so its
  behaviour can be learnt from what the sonars see. It labels the typical-environment samples.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fnn_torch import contract
from fnn_torch.sim import planner
from fnn_torch.sim.episode import SimContext, plane_cost
from fnn_torch.sim.sonar import SonarConfig, beam_body_vectors, beam_directions, body_axes
from fnn_torch.sim.vehicle import VehicleParams, VehicleState
from fnn_torch.track import Track, wrap_deg


def _validated(sonar, target_angle, speed, range_m: float = 50.0):
    sonar = np.asarray(sonar, dtype=float)
    target_angle = np.asarray(target_angle, dtype=float)
    speed = np.asarray(speed, dtype=float)
    n = len(sonar)
    if sonar.ndim != 2 or sonar.shape[1] != 5:
        raise ValueError(f"sonar must have shape (N, 5), got {sonar.shape}")
    if target_angle.shape != (n, 2):
        raise ValueError(f"target_angle must have shape ({n}, 2), got {target_angle.shape}")
    if speed.shape != (n, 1):
        raise ValueError(f"speed must have shape ({n}, 1), got {speed.shape}")
    # as in the controller contract: +inf is no return (D), -inf too close to measure (0 m), and NaN, an
    # invalid reading, an obstacle at 0 m (fail safe, never open water)
    return contract.clean_sonar(sonar, range_m), target_angle, speed


class StraightToGoal:
    """H = clip(T_H), P = clip(T_V), V = max speed: what a vehicle without obstacle avoidance flies."""

    def __init__(self, vehicle: VehicleParams | None = None, sonar: SonarConfig | None = None) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.sonar = sonar or SonarConfig()

    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        sonar, target_angle, speed = _validated(sonar, target_angle, speed, self.sonar.range_m)
        v = self.vehicle
        h = np.clip(target_angle[:, 0], -v.max_heading_change_deg, v.max_heading_change_deg)
        p = np.clip(target_angle[:, 1], -v.max_pitch_change_deg, v.max_pitch_change_deg)
        return np.column_stack([h, p, np.full(len(h), v.max_speed_mps)])


class PotentialField:
    """Khatib's artificial potential field on the five sonar beams (Khatib 1986).

    Attraction: a unit vector towards the goal (from T_H, T_V). Repulsion from each beam with range
    d < rho0: k_rep (1/d - 1/rho0) / d^2 along the beam, pointing back at the vehicle. The command turns
    the nose towards the resultant force; speed falls so that S_c(V) stays inside the nearest range.
    """

    def __init__(self, vehicle: VehicleParams | None = None, sonar: SonarConfig | None = None,
                 k_att: float = 1.0, k_rep: float = 400.0, rho0_m: float | None = None,
                 margin_m: float = 3.0, min_speed_mps: float = 0.5) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.sonar = sonar or SonarConfig()
        self.k_att, self.k_rep = k_att, k_rep
        self.rho0 = rho0_m or self.sonar.range_m
        self.margin, self.min_speed = margin_m, min_speed_mps
        self.beams = beam_body_vectors(self.sonar.side_angle_deg)

    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        sonar, target_angle, speed = _validated(sonar, target_angle, speed, self.sonar.range_m)
        v = self.vehicle
        th, tv = np.deg2rad(target_angle[:, 0]), np.deg2rad(target_angle[:, 1])
        att = self.k_att * np.stack([np.cos(tv) * np.cos(th), np.cos(tv) * np.sin(th), np.sin(tv)], axis=1)
        d = np.clip(sonar, 0.5, None)  # (N, 5)
        mag = np.where(d < self.rho0, self.k_rep * (1.0 / d - 1.0 / self.rho0) / d**2, 0.0)
        force = att - mag @ self.beams  # (N, 3) body frame
        h = np.rad2deg(np.arctan2(force[:, 1], force[:, 0]))
        p = np.rad2deg(np.arctan2(force[:, 2], np.hypot(force[:, 0], force[:, 1])))
        omega = np.deg2rad(v.max_heading_rate_dps)
        speed_cmd = np.clip(omega * (sonar.min(axis=1) - v.length_m - self.margin), self.min_speed, v.max_speed_mps)
        return np.column_stack([
            np.clip(h, -v.max_heading_change_deg, v.max_heading_change_deg),
            np.clip(p, -v.max_pitch_change_deg, v.max_pitch_change_deg),
            speed_cmd,
        ])


class Teacher:
    """Privileged look-ahead planner: sees the true geometry, acts when the way ahead is blocked.

    While the straight line to the goal is clear for the sonar range D (a swept corridor as wide as the
    vehicle plus ``corridor_m``), it flies pure pursuit at full speed. Once it is blocked, it steers for a
    point ``lookahead_cells`` moves ahead on the optimal grid path (a cost-to-go that prefers
    ``soft_m`` of clearance) in the plane of motion, and slows so that the limit distance
    S_c(V) = R(V) + l stays ``margin_m`` inside the nearest true range of the five beams. In the free
    plane it plans in whichever of the horizontal and vertical plane gives the shorter path (the paper
    avoids in one plane at a time, since turning and diving together risks losing control).
    """

    def __init__(self, vehicle: VehicleParams | None = None, sonar: SonarConfig | None = None,
                 res_m: float = 2.0, soft_m: float = 25.0, soft_weight: float = 4.0, lookahead_cells: int = 10,
                 corridor_m: float = 4.0, margin_m: float = 4.0, min_speed_mps: float = 1.0) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.sonar = sonar or SonarConfig()
        self.res_m, self.soft_m, self.soft_weight = res_m, soft_m, soft_weight
        self.lookahead, self.corridor = lookahead_cells, corridor_m
        self.margin, self.min_speed = margin_m, min_speed_mps
        self._ctx: SimContext | None = None
        self._state: VehicleState | None = None

    # -- hooks -------------------------------------------------------------------------------------------
    def reset(self, ctx: SimContext) -> None:
        self._ctx = ctx
        self.vehicle, self.sonar = ctx.vehicle, ctx.sonar
        # one plan per segment of each track (start -> goal when it has no waypoints), followed segment by
        # segment as the simulator's guidance passes the waypoints
        g = ctx.guidance
        self._track = Track([s.track for s in ctx.scenarios], "point", g.lookahead_m, g.acceptance_m)
        self._plans = [[self._plan(replace(s, start=a, goal=b, waypoints=()))
                        for a, b in zip(s.track[:-1], s.track[1:], strict=True)] for s in ctx.scenarios]
        self._group()
        self._avoiding = np.zeros(len(ctx.scenarios), dtype=bool)
        self._state = None
        self._drifting = [(i, s.disturbance) for i, s in enumerate(ctx.scenarios)
                          if any(s.disturbance.current_mps) or s.disturbance.current_swing_mps]

    def observe(self, state: VehicleState, t_s: float = 0.0) -> None:
        self._state, self._t = state, t_s
        before = self._track.segment.copy()
        self._track(state.pos, state.heading, state.pitch)  # passes waypoints as the simulator's guidance does
        if not np.array_equal(before, self._track.segment):
            self._group()

    def _group(self) -> None:
        """The vehicles grouped by the plan of the segment each flies, and each one's segment end."""
        groups: dict = {}
        for i, k in enumerate(self._track.segment):
            plan = self._plans[i][k]
            groups.setdefault(id(plan[2]), (plan, []))[1].append(i)
        self._groups = [(plan, np.array(idx)) for plan, idx in groups.values()]
        self._goal = self._track.points[np.arange(len(self._plans)), self._track.segment + 1]

    def _plan(self, scenario):
        """(plane, grid, cost) of the plane of motion with the cheaper path (see the class docstring)."""
        planes = ("horizontal", "vertical") if scenario.plane == "free" else (scenario.plane,)
        best = None
        for plane in planes:
            grid, cost = plane_cost(scenario, plane, self.vehicle.radius_m + 0.5 * self.res_m + 1.0,
                                    self.res_m, self.soft_m, self.soft_weight)
            c0 = planner.sample(grid, cost, np.array([scenario.start]))[0]
            if best is None or c0 < best[0]:
                best = (c0, plane, grid, cost)
        return best[1:]

    # -- policy ------------------------------------------------------------------------------------------
    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        if self._ctx is None or self._state is None:
            raise RuntimeError("Teacher is privileged: run it through run_episodes (reset/observe hooks)")
        sonar, target_angle, speed = _validated(sonar, target_angle, speed, self.sonar.range_m)
        v, st, world = self.vehicle, self._state, self._ctx.world
        n = len(st)
        env = np.arange(n)
        h = np.clip(target_angle[:, 0], -v.max_heading_change_deg, v.max_heading_change_deg)
        p = np.clip(target_angle[:, 1], -v.max_pitch_change_deg, v.max_pitch_change_deg)

        # avoidance starts when the way is blocked within sonar range and lasts until the whole straight
        # line to the goal is clear (otherwise it would turn back into a trap it has just left)
        near, whole = self._blocked(world, env, st)
        self._avoiding = (self._avoiding | near) & whole
        blocked = self._avoiding
        current = np.zeros((n, 3))
        for i, dist in self._drifting:
            current[i] = dist.current_at(self._t)
        for (plane, grid, cost), idx in self._groups:
            sel = idx[blocked[idx]]
            if not len(sel):
                continue
            la = planner.descend(grid, cost, st.pos[sel], self.lookahead)  # (k, 3)
            # privileged: aim off by the drift the current will cause on the way, so the ground track
            # (not just the nose) heads for the look-ahead point
            d = la - st.pos[sel] - current[sel] * (np.linalg.norm(la - st.pos[sel], axis=1)
                                                   / np.maximum(st.speed[sel], self.min_speed))[:, None]
            if plane == "horizontal":
                bearing = np.rad2deg(np.arctan2(d[:, 1], d[:, 0]) - st.heading[sel])
                h[sel] = np.clip(wrap_deg(bearing), -v.max_heading_change_deg, v.max_heading_change_deg)
            else:
                along = d[:, 0] * np.cos(st.heading[sel]) + d[:, 1] * np.sin(st.heading[sel])
                elev = np.rad2deg(np.arctan2(d[:, 2], along) - st.pitch[sel])
                p[sel] = np.clip(wrap_deg(elev), -v.max_pitch_change_deg, v.max_pitch_change_deg)

        true_range = world.ray_cast(np.repeat(env, 5), np.repeat(st.pos, 5, axis=0),
                                    beam_directions(st.heading, st.pitch, self.sonar.side_angle_deg)[:, :5]
                                    .reshape(-1, 3), self.sonar.range_m).reshape(n, 5)
        nearest = np.minimum(true_range.min(axis=1), self.sonar.range_m)
        omega = np.deg2rad(v.max_heading_rate_dps)
        speed_cmd = np.clip(omega * (nearest - v.length_m - self.margin), self.min_speed, v.max_speed_mps)
        return np.column_stack([h, p, speed_cmd])

    def _blocked(self, world, env, st: VehicleState) -> tuple[np.ndarray, np.ndarray]:
        """Whether a corridor along the straight line to the goal meets an obstacle within range D / at all."""
        to_goal = self._goal - st.pos
        dist = np.linalg.norm(to_goal, axis=1)
        u = to_goal / np.maximum(dist, 1e-9)[:, None]
        # two perpendiculars of the line: horizontal-left and "up" relative to it
        _, left, up = body_axes(np.arctan2(u[:, 1], u[:, 0]), np.arcsin(np.clip(u[:, 2], -1, 1)))
        w = self.vehicle.radius_m + self.corridor
        offsets = np.stack([np.zeros_like(left), w * left, -w * left, w * up, -w * up], axis=1)  # (N, 5, 3)
        origins = (st.pos[:, None, :] + offsets).reshape(-1, 3)
        t = world.ray_cast(np.repeat(env, 5), origins, np.repeat(u, 5, axis=0), float(dist.max()) + 1.0)
        first = t.reshape(-1, 5).min(axis=1)
        return first < np.minimum(dist, self.sonar.range_m), first < dist
