"""A REMUS 100 under the controller: 6-DOF rigid-body dynamics and its autopilots, batched over vehicles.

The equations of motion are Prestero's (2001) nonlinear model: rigid body and added mass, axial and
cross-flow drag, body lift and Munk moment, fin lift proportional to u|u| times the fin angle, propeller
thrust and torque, and the restoring moments of a centre of gravity below the centre of buoyancy
(``fnn_torch.hull.Remus100`` holds the numbers). They are written in body axes (x forward, y starboard,
z down) and integrated with fourth-order Runge-Kutta at the hull's sub-step, the fins and the shaft held
over each sub-step. The simulator's frame is x, y horizontal and z up with the heading counter-clockwise,
so at the boundary the world position is (north, -east, -down) and the heading is minus the yaw.

Autopilots turn the contract's command into fin angles and a shaft speed over one control period:

- heading and pitch: the demanded attitude moves by H (P) over the period, along a ramp, from where the
  previous command left it; it is kept within ``windup_periods`` periods' largest change of the actual
  attitude, so a vehicle slower than its commands does not wind up a debt. Each fin is set by attitude
  error and rate error with gains independent of speed (fin moments and the hull's own moments both grow
  with u|u|); the stern planes add the trim that holds the pitch against the restoring moment. In the
  horizontal plane the pitch demand holds the starting depth; in the vertical plane the heading is held;
- speed: the thrust that holds V against the axial drag plus the thrust that closes the speed error in
  ``speed_lag_s``, made by the shaft speed of that thrust, reversed (within the shaft limit) to brake.

A vehicle whose speed is near 0 has no steerage: fin forces vanish with u|u|, so it can stop but not turn
in place. The contract's speed input is the surge speed through the water, floored at 0.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from fnn_torch import contract
from fnn_torch.hull import Remus100
from fnn_torch.sim.vehicle import VehicleState, command_columns, plane_codes, substeps
from fnn_torch.spec import PLANES, VehicleParams

FLIP = np.array([1.0, -1.0, -1.0])  # simulator (x, y, z up) <-> north, east, down


def wrap_rad(a):
    return contract.wrap(a, np.pi)


def mass_matrix(h: Remus100) -> np.ndarray:
    """Rigid-body plus added mass (6, 6) about the centre of buoyancy, centre of gravity z_g below it."""
    m, zg = h.mass_kg, h.z_g_m
    return np.array([
        [m - h.x_udot, 0, 0, 0, m * zg, 0],
        [0, m - h.y_vdot, 0, -m * zg, 0, -h.y_rdot],
        [0, 0, m - h.z_wdot, 0, -h.z_qdot, 0],
        [0, -m * zg, 0, h.i_xx - h.k_pdot, 0, 0],
        [m * zg, 0, -h.m_wdot, 0, h.i_yy - h.m_qdot, 0],
        [0, -h.n_vdot, 0, 0, 0, h.i_zz - h.n_rdot],
    ], dtype=float)


def rpm_per_mps(h: Remus100) -> float:
    """Shaft speed that holds 1 m/s straight and level: thrust k n^2 balances the axial drag -X_uu u^2."""
    return float(np.sqrt(-h.x_uu * h.rpm_ref ** 2 / h.thrust_ref_n))


def body_rates(h: Remus100, euler: np.ndarray, nu: np.ndarray, rudder, stern, rpm) -> np.ndarray:
    """Forces and moments (N, 6) on vehicles with Euler angles (N, 3) (roll, pitch, yaw) and body velocities
    ``nu`` (N, 6) (u, v, w, p, q, r), fins in rad and the shaft in rpm (N,)."""
    m, zg, w_n, b_n = h.mass_kg, h.z_g_m, h.weight_n, h.buoyancy_n
    sphi, cphi = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    sth, cth = np.sin(euler[:, 1]), np.cos(euler[:, 1])
    u, v, w, p, q, r = nu.T
    heavy = w_n - b_n
    fin = u * np.abs(u)
    shaft = rpm * np.abs(rpm) / h.rpm_ref ** 2
    x = (-heavy * sth + h.x_uu * u * np.abs(u) + (h.x_wq - m) * w * q + h.x_qq * q * q + (h.x_vr + m) * v * r
         + h.x_rr * r * r - m * zg * p * r + h.thrust_ref_n * shaft)
    y = (heavy * cth * sphi + h.y_vv * v * np.abs(v) + h.y_rr * r * np.abs(r) + h.y_uv * u * v
         + (h.y_wp + m) * w * p + (h.y_ur - m) * u * r - m * zg * q * r + h.y_pq * p * q + h.y_uudr * fin * rudder)
    z = (heavy * cth * cphi + h.z_ww * w * np.abs(w) + h.z_qq * q * np.abs(q) + h.z_uw * u * w
         + (h.z_uq + m) * u * q + (h.z_vp - m) * v * p + m * zg * (p * p + q * q) + h.z_rp * r * p
         + h.z_uuds * fin * stern)
    k = (-zg * w_n * cth * sphi + h.k_pp * p * np.abs(p) - (h.i_zz - h.i_yy) * q * r - m * zg * w * p
         + m * zg * u * r + h.torque_ref_nm * shaft)
    mm = (-zg * w_n * sth + h.m_ww * w * np.abs(w) + h.m_qq * q * np.abs(q) + (h.m_rp - (h.i_xx - h.i_zz)) * r * p
          + m * zg * (v * r - w * q) + h.m_uq * u * q + h.m_uw * u * w + h.m_vp * v * p + h.m_uuds * fin * stern)
    n = (h.n_vv * v * np.abs(v) + h.n_rr * r * np.abs(r) + h.n_uv * u * v + (h.n_pq - (h.i_yy - h.i_xx)) * p * q
         + h.n_wp * w * p + h.n_ur * u * r + h.n_uudr * fin * rudder)
    return np.stack([x, y, z, k, mm, n], axis=1)


def euler_rates(euler: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity in north-east-down axes (N, 3) and Euler-angle rates (N, 3) of body velocities ``nu``."""
    sphi, cphi = np.sin(euler[:, 0]), np.cos(euler[:, 0])
    sth, cth = np.sin(euler[:, 1]), np.cos(euler[:, 1])
    spsi, cpsi = np.sin(euler[:, 2]), np.cos(euler[:, 2])
    u, v, w, p, q, r = nu.T
    vel = np.stack([
        cpsi * cth * u + (cpsi * sth * sphi - spsi * cphi) * v + (spsi * sphi + cpsi * cphi * sth) * w,
        spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (sth * spsi * cphi - cpsi * sphi) * w,
        -sth * u + cth * sphi * v + cth * cphi * w,
    ], axis=1)
    rates = np.stack([p + (sphi * q + cphi * r) * sth / cth, cphi * q - sphi * r, (sphi * q + cphi * r) / cth],
                     axis=1)
    return vel, rates


class Remus100Plant:
    """N REMUS 100s flown by their autopilots; ``reset`` then ``step`` once per control period.

    The plant keeps its own full state (position, roll, pitch, yaw, body velocities, fin angles, shaft
    speed); ``step`` returns what the simulator and the controller see of it as a ``VehicleState``.
    """

    def __init__(self, hull: Remus100, vehicle: VehicleParams) -> None:
        hull.check_period(vehicle.dt_s)
        self.hull, self.vehicle = hull, vehicle
        self.minv = np.linalg.inv(mass_matrix(hull))
        self.surge_mass = hull.mass_kg - hull.x_udot
        self.rpm_per_mps = rpm_per_mps(hull)
        self.n_sub, self.h = substeps(vehicle.dt_s, hull.substep_s)
        self.fin_max = np.deg2rad(hull.fin_max_deg)
        self.max_pitch = np.deg2rad(min(hull.max_pitch_deg, vehicle.max_pitch_deg))

    def reset(self, state) -> None:
        """Start every vehicle at ``state``'s pose, moving straight at its speed, the shaft at its speed."""
        n = len(state)
        self.pos = state.pos * FLIP  # north, east, down
        self.euler = np.column_stack([np.zeros(n), state.pitch, -state.heading])
        self.nu = np.zeros((n, 6))
        self.nu[:, 0] = state.speed
        self.fins = np.zeros((n, 2))  # rudder, stern planes (rad)
        self.rpm = state.speed * self.rpm_per_mps
        self.depth = self.pos[:, 2].copy()  # the depth a horizontal-plane flight holds
        self.demand = self.euler[:, 1:].copy()  # pitch, yaw where the last command left the autopilots

    def step(self, state, command: np.ndarray, current=None, plane="free", hold_heading=None):
        """One control period of every vehicle under ``command`` (N, 3) H deg, P deg, V m/s (non-finite H or P
        read as 0, a non-finite V as a stop); ``current`` (N, 3) or (3,) m/s in the simulator's frame."""
        n, v = len(self.pos), self.vehicle
        h_cmd, p_cmd, v_cmd = command_columns(command, n)
        codes = plane_codes(plane, n)
        vertical, horizontal = codes == PLANES.index("vertical"), codes == PLANES.index("horizontal")
        held = -(state.heading if hold_heading is None else np.broadcast_to(np.asarray(hold_heading, float), (n,)))
        change = np.deg2rad(np.column_stack([np.clip(p_cmd, -v.max_pitch_change_deg, v.max_pitch_change_deg),
                                             -np.clip(h_cmd, -v.max_heading_change_deg, v.max_heading_change_deg)]))
        start, end = self._demands(change, held, vertical, horizontal)
        speed = np.clip(v_cmd, v.min_speed_mps, v.max_speed_mps)
        flow = np.zeros((n, 3)) if current is None else np.broadcast_to(np.asarray(current, float), (n, 3)) * FLIP
        rate = wrap_rad(end - start) / v.dt_s
        for k in range(self.n_sub):
            demand = start + rate * (k + 1) * self.h
            if horizontal.any():
                demand[:, 0] = np.where(horizontal, self._depth_pitch(), demand[:, 0])
            self._actuate(*self._autopilot(demand, rate, speed))
            self._integrate(flow)
        return VehicleState(pos=self.pos * FLIP, heading=wrap_rad(-self.euler[:, 2]), pitch=self.euler[:, 1].copy(),
                            speed=np.maximum(self.nu[:, 0], 0.0))

    def open_loop(self, rudder, stern, rpm, seconds: float) -> None:
        """Fly ``seconds`` with the fins (rad) and the shaft (rpm) held where they are set, no autopilot."""
        n = len(self.pos)
        self.fins = np.column_stack([np.broadcast_to(rudder, (n,)), np.broadcast_to(stern, (n,))]).astype(float)
        self.rpm = np.broadcast_to(np.asarray(rpm, dtype=float), (n,)).copy()
        for _ in range(round(seconds / self.h)):
            self._integrate(np.zeros((n, 3)))

    def actuators(self) -> np.ndarray:
        """Rudder and stern-plane angles (deg) and shaft speed (rpm) of every vehicle, (N, 3)."""
        return np.column_stack([np.rad2deg(self.fins), self.rpm])

    def _demands(self, change, held, vertical, horizontal) -> tuple[np.ndarray, np.ndarray]:
        """Pitch and yaw demands (N, 2) at the start and the end of this period: the last ones moved by
        ``change``, kept within ``windup_periods`` periods' largest change of the actual attitude."""
        v, hl = self.vehicle, self.hull
        actual = self.euler[:, 1:]
        span = np.minimum(hl.windup_periods * np.deg2rad([v.max_pitch_change_deg, v.max_heading_change_deg]),
                          0.5 * np.pi)  # a lead past 180 deg would wrap and turn the rudder the other way
        start = actual + np.clip(wrap_rad(self.demand - actual), -span, span)
        end = actual + np.clip(wrap_rad(start + change - actual), -span, span)
        end[:, 0] = np.clip(end[:, 0], -self.max_pitch, self.max_pitch)
        start[:, 1] = np.where(vertical, held, start[:, 1])
        end[:, 1] = np.where(vertical, held, end[:, 1])
        start[:, 0] = np.where(horizontal, 0.0, start[:, 0])
        end[:, 0] = np.where(horizontal, 0.0, end[:, 0])
        self.demand = wrap_rad(end)
        return start, end

    def _depth_pitch(self) -> np.ndarray:
        """Pitch demand that returns a horizontal-plane flight to its depth (nose up when too deep)."""
        lim = 0.5 * self.max_pitch
        return np.clip(self.hull.depth_gain_rad_per_m * (self.pos[:, 2] - self.depth), -lim, lim)

    def _autopilot(self, demand, rate, speed):
        """Rudder, stern-plane (rad) and shaft (rpm) demands (N,) of the heading, pitch and speed loops."""
        hl = self.hull
        u, q, r = self.nu[:, 0], self.nu[:, 4], self.nu[:, 5]
        pitch, yaw = self.euler[:, 1], self.euler[:, 2]
        # a positive rudder or stern-plane angle turns the nose to port or down (N_uudr, M_uuds < 0)
        rudder = -(hl.attitude_gain * wrap_rad(demand[:, 1] - yaw) + hl.rate_gain * (rate[:, 1] - r))
        trim = hl.z_g_m * hl.weight_n * np.sin(pitch) / (hl.m_uuds * np.maximum(np.abs(u), hl.steerage_mps) ** 2)
        stern = trim - (hl.attitude_gain * (demand[:, 0] - pitch) + hl.rate_gain * (rate[:, 0] - q))
        thrust = -hl.x_uu * speed * speed + self.surge_mass * (speed - u) / hl.speed_lag_s
        rpm = np.sign(thrust) * np.sqrt(np.abs(thrust) / hl.thrust_ref_n) * hl.rpm_ref
        return rudder, stern, rpm

    def _actuate(self, rudder, stern, rpm) -> None:
        """Move the fins and the shaft towards their demands: saturation, a first-order lag, a rate limit."""
        hl, h = self.hull, self.h
        want = np.clip(np.column_stack([rudder, stern]), -self.fin_max, self.fin_max)
        step = (want - self.fins) * (1 - np.exp(-h / hl.fin_lag_s)) if hl.fin_lag_s > 0 else want - self.fins
        max_step = np.deg2rad(hl.fin_rate_dps) * h
        self.fins = self.fins + np.clip(step, -max_step, max_step)
        low = -hl.rpm_max if hl.reverse else 0.0
        want_rpm = np.clip(rpm, low, hl.rpm_max)
        self.rpm = (self.rpm + (want_rpm - self.rpm) * (1 - np.exp(-h / hl.rpm_lag_s)) if hl.rpm_lag_s > 0
                    else want_rpm)

    def _integrate(self, flow: np.ndarray) -> None:
        """One fourth-order Runge-Kutta sub-step of position, attitude and body velocities, actuators held."""
        hl, h = self.hull, self.h
        rudder, stern, rpm = self.fins[:, 0], self.fins[:, 1], self.rpm

        def rates(euler, nu):
            vel, e_dot = euler_rates(euler, nu)
            return vel + flow, e_dot, body_rates(hl, euler, nu, rudder, stern, rpm) @ self.minv.T

        e0, n0 = self.euler, self.nu
        p1, e1, a1 = rates(e0, n0)
        p2, e2, a2 = rates(e0 + 0.5 * h * e1, n0 + 0.5 * h * a1)
        p3, e3, a3 = rates(e0 + 0.5 * h * e2, n0 + 0.5 * h * a2)
        p4, e4, a4 = rates(e0 + h * e3, n0 + h * a3)
        self.pos = self.pos + h / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
        self.euler = self.euler + h / 6 * (e1 + 2 * e2 + 2 * e3 + e4)
        self.nu = self.nu + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.euler[:, 0] = wrap_rad(self.euler[:, 0])
        self.euler[:, 2] = wrap_rad(self.euler[:, 2])


# --- the vehicle's limits, measured by flying the model (they feed R(V) in S_c and the exported metadata) ---

def _free(hull: Remus100) -> VehicleParams:
    """Limits wide enough that only the model's own physics bounds a manoeuvre."""
    return VehicleParams(max_speed_mps=10.0, max_heading_rate_dps=45.0, max_pitch_rate_dps=45.0,
                         max_pitch_deg=min(hull.max_pitch_deg, 89.0), dt_s=1.0)


def fly(hull: Remus100, speed0, command, periods: int, plane="free", vehicle=None) -> list[VehicleState]:
    """Fly N vehicles from straight and level at ``speed0`` (N,) under a fixed ``command`` (N, 3): the states
    after each period."""
    speed0 = np.asarray(speed0, dtype=float)
    plant = Remus100Plant(hull, vehicle or _free(hull))
    state = VehicleState.create(np.zeros((len(speed0), 3)), 0.0, 0.0, speed0)
    plant.reset(state)
    states = []
    for _ in range(periods):
        state = plant.step(state, command, plane=plane)
        states.append(state)
    return states


def steady_speed(hull: Remus100, rpm) -> np.ndarray:
    """Speed (m/s) the model settles at with the shaft held at ``rpm`` (N,), the autopilot holding it straight
    and level (the hull is directionally unstable with fins fixed at 0: it would spiral)."""
    rpm = np.atleast_1d(np.asarray(rpm, dtype=float))
    n = len(rpm)
    plant = Remus100Plant(hull, _free(hull))
    plant.reset(VehicleState.create(np.zeros((n, 3)), speed=rpm / plant.rpm_per_mps))
    level, still = np.zeros((n, 2)), np.zeros((n, 2))
    for _ in range(int(120 / plant.h)):
        rudder, stern, _ = plant._autopilot(level, still, np.zeros(n))
        plant._actuate(rudder, stern, rpm)
        plant._integrate(np.zeros((n, 3)))
    return plant.nu[:, 0].copy()


def turn_table(hull: Remus100, speeds, periods: int = 60) -> dict[str, np.ndarray]:
    """Steady turns under the autopilot, the rudder at its limit, at each speed (m/s, N,): the yaw rate (deg/s)
    and the turning radius (m) over the last 20 periods."""
    speeds = np.asarray(speeds, dtype=float)
    command = np.column_stack([np.full(len(speeds), 90.0), np.zeros(len(speeds)), speeds])
    states = fly(hull, speeds, command, periods, plane="horizontal")
    heading = np.unwrap(np.array([s.heading for s in states]), axis=0)
    rate = np.rad2deg(heading[-1] - heading[-21]) / 20.0
    pos = np.array([s.pos for s in states])[-20:]
    arc = np.linalg.norm(np.diff(pos[..., :2], axis=0), axis=2).sum(axis=0)
    radius = arc / np.deg2rad(np.abs(rate) * 19.0)
    return {"speed_mps": np.array([s.speed for s in states])[-20:].mean(axis=0), "rate_dps": rate,
            "radius_m": radius}


def pitch_rate(hull: Remus100, speed: float, periods: int = 8) -> float:
    """Largest pitch change (deg) in one period of a full nose-up command from level at ``speed``, over the
    periods that end below 90 % of the pitch limit (the limit itself would cut the last one short)."""
    states = fly(hull, [speed], np.array([[0.0, 90.0, speed]]), periods)
    pitch = np.rad2deg(np.concatenate([[0.0], [s.pitch[0] for s in states]]))
    below = pitch[1:] < 0.9 * hull.max_pitch_deg
    below[0] = True  # the first period counts even when it already reaches the limit
    return float(np.diff(pitch)[below].max())


def stopping_distance(hull: Remus100, speeds) -> np.ndarray:
    """Distance (m) run from straight and level at each speed (N,) after a command to stop (V = 0), until the
    speed is below 5 cm/s; inf for a vehicle still faster after 120 s (one that cannot reverse its shaft)."""
    speeds = np.asarray(speeds, dtype=float)
    states = fly(hull, speeds, np.column_stack([np.zeros((len(speeds), 2)), np.zeros(len(speeds))]), 120)
    x = np.array([s.pos[:, 0] for s in states])
    u = np.array([s.speed for s in states])
    stopped = u < 0.05  # 5 cm/s
    first = np.argmax(stopped, axis=0)
    return np.where(stopped.any(axis=0), x[first, np.arange(len(speeds))], np.inf)


def measured_limits(hull: Remus100, base: VehicleParams) -> VehicleParams:
    """``base`` (length, radius, period, envelope) with the limits of the model: top speed at the shaft limit,
    the heading rate of its tightest turn commanded at that speed (so S_c = V / omega + l equals R(V) + l at
    the speed that turn settles at), the
    pitch rate of a full pitch-up, its pitch limit, and the deceleration a that bounds every measured stop
    from above (d_stop <= V^2 / 2a). A hull that cannot stop (``reverse=false``: it only coasts) cannot fly
    the stop envelope, which is refused."""
    limits = dict(_limits(hull))  # a copy: the cached measurement stays as measured
    if limits["max_accel_mps2"] <= 0:
        if base.stop_envelope:
            raise ValueError("vehicle.hull.reverse=false: this REMUS cannot stop within 120 s, so the stop "
                             "envelope has no deceleration to count on; set vehicle.stop_envelope=false")
        limits["max_accel_mps2"] = _coasting_decel(hull, limits["max_speed_mps"])
    return base.replace(dynamics="remus100", hull=hull, **limits)


def _coasting_decel(hull: Remus100, speed: float) -> float:
    """The drag's deceleration at ``speed`` (m/s^2): the limits' acceleration for a vehicle that only coasts."""
    return float(-hull.x_uu * speed * speed / (hull.mass_kg - hull.x_udot))


@lru_cache(maxsize=16)
def _limits(hull: Remus100) -> dict:
    v_max = float(steady_speed(hull, hull.rpm_max)[0])
    turn = turn_table(hull, [v_max])
    speeds = np.linspace(0.25, 1.0, 4) * v_max
    decel = float(np.min(speeds ** 2 / (2 * stopping_distance(hull, speeds))))  # 0 if one never stops
    rate = round(float(abs(turn["rate_dps"][0])), 2)
    return {"max_speed_mps": round(v_max, 3), "min_speed_mps": 0.0, "max_heading_rate_dps": rate,
            "max_pitch_rate_dps": round(pitch_rate(hull, v_max), 2), "max_pitch_deg": hull.max_pitch_deg,
            "max_accel_mps2": round(decel, 3), "min_steerage_mps": steerage_speed(hull, rate)}


#: the share of the top turn rate that counts as steerage: below the speed whose full-rudder turn reaches it, the
#: fins' forces (which grow with u^2) turn the vehicle too slowly for the escape to count on a turn
STEERAGE_SHARE = 0.25


def steerage_speed(hull: Remus100, top_rate_dps: float) -> float:
    """The lowest speed (m/s, 0.05 m/s steps) whose steady full-rudder turn under the autopilot reaches
    ``STEERAGE_SHARE`` of the top turn rate: the vehicle's minimum steerage speed."""
    speeds = np.arange(0.05, 1.55, 0.05)
    rates = np.abs(turn_table(hull, speeds)["rate_dps"])
    fast = np.flatnonzero(rates >= STEERAGE_SHARE * top_rate_dps)
    return round(float(speeds[fast[0]]), 2) if len(fast) else round(float(speeds[-1]), 2)
