"""The controller contract's input math, written once for numpy arrays and torch tensors alike.

Every room that turns raw readings into the networks' inputs calls these functions: the torch model
(``models.auv``), the numpy reference of the benchmark and of closed-loop training, the reference
controllers and the guidance of the simulator. The exported graph (``export.graph``) arranges the same
rules into a few ONNX nodes, and the tests hold it to these functions on any input. Each function takes numpy arrays
or torch tensors and answers in kind (array-API style: only names that numpy and torch share), so this
module imports neither torch nor anything of the package.

==================  =====================================================================================
rule                definition
==================  =====================================================================================
sonar clean-up      NaN (invalid) -> 0 m (fail safe), -inf (too close) -> 0 m, +inf (no return) -> D,
                    then clamped to [0, D]
speed clean-up      non-finite -> the top speed (the largest, most cautious S_c), clamped to [V_min, V_max]
S_c (eq. 7)         S_c(V) = R(V) + l with R(V) = V / omega_max, the smallest turning radius at V
                    (the paper: "maximum turning radius"; read as the tightest turn's radius);
                    the I/O/D labels need S_c(V_max) < D
distance feature u  d / S_c below S_c (I), 1 + (d - S_c) / (D - S_c) from S_c to D (O), 2 at D
angle wrap          degrees into (-180, 180], the paper's range of theta_St and theta_V (eq. 3-4); a goal
                    exactly astern is +180 (PB: turn left); non-finite -> 0 (hold the course)
altitude floor      (contract 2) altimeter range NaN (invalid) -> 0 m (fail safe), +inf -> no bottom in
                    range; below ``min_altitude_m`` the pitch command is at least 0: never nose down
stop envelope       (optional, metadata ``stop_margin_m``, ``stop_beams``, ``stop_width_m``, ``stop_height_m``)
                    V <= sqrt(a^2 dt^2 + 2 a max(0, d - d0)) - a dt, d the distance ahead of the nearest echo it
                    reads (``nearest_echo``; ``path``: the echoes of S1 and S2 within ``stop_width_m`` and those
                    of S4 and S5 within ``stop_height_m`` of the line of travel, at their distance along it;
                    a file without ``stop_height_m`` reads S4 and S5 within ``stop_width_m``): the vehicle flies
                    V dt this period and can still stop d0 short of the echo (a the deceleration limit, dt the
                    control period)
drift correction    (contract 4) the velocity over ground in the body frame (forward, left, up) m/s, as a
                    Doppler velocity log measures it: T_H -= atan2(left, forward), T_V -= atan2(up, forward),
                    each clipped to +-``DRIFT_MAX_DEG``, so that the course over ground, not the nose, points
                    at the goal (a cross current no longer carries the vehicle off its line). Where a component
                    is not finite (NaN: no bottom lock) or the forward speed over ground is below
                    ``DRIFT_MIN_MPS``, no correction: the contract-3 command
lost side echo      (contract 5, the escape's) per side beam S1 / S2, m = the travel left until the echo it last
                    read within S_c(V) and within ``memory_m`` is astern: d cos(theta) + l when it reads one, else
                    m - V dt, at least 0; while every beam reads D and m > 0, H never turns towards that side
                    (S1: H <= 0, S2: H >= 0)
side echo in the    (contract 5, the escape's) a commanded V <= ``stuck_mps`` with S3 clear and an echo of S1 or S2
way                 in the stop envelope's path: H = the full turn away from the nearer of them
==================  =====================================================================================

Five versions of the ONNX file's inputs exist; every loader accepts each (``INPUTS``). Contract 3 carries
the runtime stages' state (``STATE_V3``): the file holds the sonar hold and the trap escape too, reads
``state`` and answers ``state_out``, which the caller feeds back next period. Contract 4 adds ``velocity``,
the velocity over ground, NaN where it is unknown (the contract-3 command). Contract 5 adds two state columns
(``STATE``): the escape's memory of a side echo it lost (``lost_echo``), so that a vehicle whose beams all read
open water does not turn back into the obstacle it has just turned away from.
"""

from __future__ import annotations

import math
import sys

import numpy as np

#: S_c(V_max) must stay this fraction of D below D, so that the O label keeps a finite width
S_C_MARGIN = 0.999

CONTRACT_V1 = "fnn_torch.controller/1"
CONTRACT_V2 = "fnn_torch.controller/2"  # adds the altimeter and the altitude floor
CONTRACT_V3 = "fnn_torch.controller/3"  # adds the state: the sonar hold and the trap escape inside the file
CONTRACT_V4 = "fnn_torch.controller/4"  # adds the velocity over ground: the drift correction
CONTRACT_V5 = "fnn_torch.controller/5"  # adds the escape's memory of a lost side echo to the state
CONTRACT = CONTRACT_V5  # what the export writes
#: the contracts whose file holds the hold and the escape, with state
STATEFUL = (CONTRACT_V3, CONTRACT_V4, CONTRACT_V5)
VELOCITY = (CONTRACT_V4, CONTRACT_V5)  # the contracts whose file reads the velocity over ground

#: the drift correction's forward speed over ground below which it corrects nothing (m/s; a vehicle at rest in
#: a current has no course to correct) and its largest correction of each angle (deg)
DRIFT_MIN_MPS = 0.5
DRIFT_MAX_DEG = 30.0

#: contract 3's state per vehicle, in order (float32 [N, len(STATE)]), and the value that starts a mission:
#: each beam's held echo (m, -1 = nothing held; ``runtime.SonarHold``), the periods it has been held and the
#: periods in a row with an echo; the escape's mode (0 cruise, 1 follow), side (+1 the wall on the right),
#: count of the turn from the goal (deg), periods hemmed in, stopped and without the wall, net turn while
#: cruising (deg; ``runtime.TrapEscape``); whether the vehicle may turn (0 for a flight held in its vertical
#: plane, which never follows a wall and creeps instead); and whether the escape is on (0: the hold alone)
STATE_V3 = (*(f"hold_echo_{b}" for b in ("S1", "S2", "S3", "S4", "S5")),
            *(f"hold_age_{b}" for b in ("S1", "S2", "S3", "S4", "S5")),
            *(f"hold_streak_{b}" for b in ("S1", "S2", "S3", "S4", "S5")),
            "escape_mode", "escape_side", "escape_turned", "escape_hemmed", "escape_stuck", "escape_lost",
            "escape_circling", "can_turn", "escape_on")
STATE_INITIAL_V3 = (-1.0,) * 5 + (0.0,) * 10 + (0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0)
#: contract 5's state: contract 3's, then per side beam (S1, S2) the travel left before the side echo it last read
#: within S_c is astern (m, 0: none; ``lost_echo``)
STATE = (*STATE_V3, "memory_S1", "memory_S2")
STATE_INITIAL = (*STATE_INITIAL_V3, 0.0, 0.0)
NOTHING_HELD = -1.0  # a held echo below 0 m: no echo held

#: the ONNX inputs (name, width) of each contract, float32 [N, width]
INPUTS = {
    CONTRACT_V1: (("sonar", 5), ("target_angle", 2), ("speed", 1)),
    CONTRACT_V2: (("sonar", 5), ("target_angle", 2), ("speed", 1), ("altitude", 1)),
    CONTRACT_V3: (("sonar", 5), ("target_angle", 2), ("speed", 1), ("altitude", 1), ("state", len(STATE_V3))),
    CONTRACT_V4: (("sonar", 5), ("target_angle", 2), ("speed", 1), ("altitude", 1), ("state", len(STATE_V3)),
                  ("velocity", 3)),
    CONTRACT_V5: (("sonar", 5), ("target_angle", 2), ("speed", 1), ("altitude", 1), ("state", len(STATE)),
                  ("velocity", 3)),
}
#: each stateful contract's state columns and the state that starts a mission
STATES = {CONTRACT_V3: STATE_V3, CONTRACT_V4: STATE_V3, CONTRACT_V5: STATE}
STATES_INITIAL = {CONTRACT_V3: STATE_INITIAL_V3, CONTRACT_V4: STATE_INITIAL_V3, CONTRACT_V5: STATE_INITIAL}
OUTPUT = ("command", 3)
#: the ONNX outputs (name, width) of each contract
OUTPUTS = {CONTRACT_V1: (OUTPUT,), CONTRACT_V2: (OUTPUT,)} | {c: (OUTPUT, ("state_out", len(STATES[c])))
                                                              for c in STATEFUL}


def _xp(x):
    """The array namespace of ``x``: torch for tensors, numpy otherwise (torch is never imported here)."""
    return sys.modules["torch"] if type(x).__module__.startswith("torch") else np


def clean_sonar(d, range_m: float):
    """Ranges (..., 5) m as the contract reads them: NaN and -inf -> 0 m, +inf -> D, clamped to [0, D]."""
    xp = _xp(d)
    return xp.clip(xp.where(xp.isnan(d), 0.0, d), 0.0, range_m)


def _finite(x):
    """``isfinite`` as one comparison, |x| < inf (False for NaN and +-inf)."""
    xp = _xp(x)
    return xp.abs(x) < math.inf


def clean_speed(v, min_speed_mps: float, max_speed_mps: float):
    """Speed (..., 1) m/s as the contract reads it: non-finite -> the top speed, clamped to the range.

    ``v > -inf`` is False for NaN and -inf only; +inf passes and the clamp takes it to the top speed."""
    xp = _xp(v)
    return xp.clip(xp.where(v > -math.inf, v, max_speed_mps), min_speed_mps, max_speed_mps)


def limit_distance(v, max_heading_rate_dps: float, length_m: float):
    """Eq. (7) taken with equality: S_c(V) = V / omega_max + l, metres, for a speed V in m/s."""
    return v * (1.0 / math.radians(max_heading_rate_dps)) + length_m


def check_limit_below_range(max_speed_mps: float, max_heading_rate_dps: float, length_m: float,
                            range_m: float, who: str) -> float:
    """S_c at the top speed, or a ValueError naming ``who`` when it reaches the sonar range D."""
    top = float(limit_distance(max_speed_mps, max_heading_rate_dps, length_m))
    if top >= S_C_MARGIN * range_m:
        raise ValueError(f"{who}: the limit distance at top speed S_c({max_speed_mps:g} m/s) = {top:.1f} m reaches "
                         f"the sonar range D = {range_m:g} m; the I/O/D labels need S_c < D (raise sonar.range_m "
                         "or lower vehicle.max_speed_mps)")
    return top


def distance_feature(d, s_c, range_m: float):
    """The normalised distance u in [0, 2] of clean ranges ``d`` (..., 5) against S_c (..., 1) < D."""
    xp = _xp(d)
    return xp.where(d < s_c, d / s_c, 1.0 + (d - s_c) / (range_m - s_c))


def wrap(a, half_turn: float):
    """Angles into (-half_turn, half_turn] (180 for degrees, pi for radians); NaN stays NaN.

    a - 2 h ceil((a - h) / 2 h): the ceil puts an angle exactly on -h + 2 k h at +h; the clip catches the
    last ulp."""
    xp = _xp(a)
    return xp.clip(a - 2.0 * half_turn * xp.ceil((a - half_turn) / (2.0 * half_turn)), -half_turn, half_turn)


def wrap_deg(a):
    """Degrees into (-180, 180]; NaN stays NaN (the simulator's edge, where angles are always finite)."""
    return wrap(a, 180.0)


def clean_angle(a):
    """Target angles (..., 2) deg as the contract reads them: wrapped into (-180, 180], non-finite -> 0."""
    xp = _xp(a)
    return wrap_deg(xp.where(_finite(a), a, 0.0))


def drift_angles(velocity, min_mps: float = DRIFT_MIN_MPS, max_deg: float = DRIFT_MAX_DEG):
    """The course over ground's angles (..., 2) deg off the nose, to the left and up, of the velocity over
    ground (..., 3) m/s in the body frame (forward, left, up): atan2(left, forward) and atan2(up, forward),
    clipped to +-``max_deg``; 0 where a component is not finite or the forward speed is below ``min_mps``."""
    xp = _xp(velocity)
    forward, across = velocity[..., :1], velocity[..., 1:]
    known = (forward >= min_mps) & _finite(velocity[..., 1:2]) & _finite(velocity[..., 2:3]) & (forward < math.inf)
    # atan2 of a forward speed > 0: atan of the ratio (one Div and one Atan in ONNX, as in torch and numpy)
    angles = xp.arctan(xp.where(known, across, 0.0) / xp.where(known, forward, 1.0)) * (180.0 / math.pi)
    return xp.clip(angles, -max_deg, max_deg)


def correct_target(target_angle, velocity, min_mps: float = DRIFT_MIN_MPS, max_deg: float = DRIFT_MAX_DEG):
    """Target angles (..., 2) deg towards which the course over ground, not the nose, points: ``target_angle``
    less ``drift_angles`` (not wrapped; ``clean_angle`` wraps)."""
    return target_angle - drift_angles(velocity, min_mps, max_deg)


def features(sonar, target_angle, speed, range_m: float, min_speed_mps: float, max_speed_mps: float,
             max_heading_rate_dps: float, length_m: float):
    """(u (..., 5), T (..., 2)): the networks' distance features and wrapped target angles from raw inputs."""
    d = clean_sonar(sonar, range_m)
    s_c = limit_distance(clean_speed(speed, min_speed_mps, max_speed_mps), max_heading_rate_dps, length_m)
    return distance_feature(d, s_c, range_m), clean_angle(target_angle)


def stop_speed(forward_m, accel_mps2: float, dt_s: float, margin_m: float):
    """The stop envelope's top speed (..., 1) for clean distances ahead d (..., 1) m: the largest V with
    V dt + V^2 / 2a <= d - margin, so that after this period at V the vehicle can still stop short of the
    echo by ``margin_m``. A vehicle that keeps within it and decelerates at ``accel_mps2`` never comes
    closer than the margin to a static obstacle ahead (``tests/test_contract.py`` holds the law)."""
    xp = _xp(forward_m)
    room = xp.clip(forward_m - margin_m, 0.0, None)
    return xp.sqrt((accel_mps2 * dt_s) ** 2 + 2.0 * accel_mps2 * room) - accel_mps2 * dt_s


#: the echoes the stop envelope reads (``VehicleParams.stop_beams``, metadata ``stop_beams``)
STOP_BEAMS = ("path", "all", "forward")
#: the rule of an envelope whose file or checkpoint predates the rule's keys: the forward beam S3 alone
LEGACY_STOP_RULE = {"stop_beams": "forward", "stop_width_m": 0.0}


def stop_beams(beams: str, side_angle_deg: float, width_m: float,
               height_m: float | None = None) -> tuple[list[float], list[float]]:
    """(ahead, within) of the five beams for ``nearest_echo``: cos of each beam's angle off the nose, and the
    range up to which its echo counts (``path``: d sin(theta) <= width_m for S1 and S2, <= height_m for S4 and
    S5, None: width_m; every echo for ``all``; S3 alone for ``forward``)."""
    if beams not in STOP_BEAMS:
        raise ValueError(f"stop_beams must be one of {STOP_BEAMS}, got {beams!r}")
    if beams == "all":
        return [1.0] * 5, [math.inf] * 5
    if beams == "forward":
        return [1.0] * 5, [-math.inf, -math.inf, math.inf, -math.inf, -math.inf]
    c, sin = math.cos(math.radians(side_angle_deg)), math.sin(math.radians(side_angle_deg))
    side, up = width_m / sin, (width_m if height_m is None else height_m) / sin
    return [c, c, 1.0, c, c], [side, side, math.inf, up, up]


def nearest_echo(sonar, range_m: float, beams: str = "path", side_angle_deg: float = 30.0, width_m: float = 0.0,
                 height_m: float | None = None):
    """The clean distance (N, 1) m ahead that the stop envelope keeps the vehicle short of:

    ``path``     the nearest echo inside the path: a beam at angle theta off the nose whose echo at range d
                 lies within ``width_m`` (S1, S2: d sin theta <= width_m) or ``height_m`` (S4, S5: d sin theta
                 <= height_m; None: ``width_m``) of the line of travel counts at its distance along that line,
                 d cos theta; S3 always counts (theta = 0)
    ``all``      the nearest echo of the five beams
    ``forward``  the forward beam S3
    """
    ahead, within = stop_beams(beams, side_angle_deg, width_m, height_m)
    if beams == "forward":
        return clean_sonar(sonar[:, 2:3], range_m)
    d = clean_sonar(sonar, range_m)
    xp = _xp(d)
    if beams == "path":
        d = xp.where(d <= xp.asarray(within, dtype=d.dtype), d * xp.asarray(ahead, dtype=d.dtype), range_m)
    return d.min(axis=-1, keepdims=True) if xp is np else d.amin(dim=-1, keepdim=True)


def command_ceiling(hi, sonar, range_m: float, accel_mps2: float, dt_s: float, margin_m: float,
                    beams: str = "path", side_angle_deg: float = 30.0, width_m: float = 2.0,
                    height_m: float | None = None):
    """The upper bound (N, 3) of the command [H, P, V] under the stop envelope: ``hi`` (3,) with V's bound
    lowered to ``stop_speed`` of ``nearest_echo`` (NaN reads as 0 m: the vehicle stops)."""
    xp = _xp(sonar)
    near = nearest_echo(sonar, range_m, beams, side_angle_deg, width_m, height_m)
    stop = stop_speed(near, accel_mps2, dt_s, margin_m)  # (N, 1)
    only_v = xp.asarray([0.0, 0.0, 1.0], dtype=stop.dtype)
    return xp.minimum(hi, stop * only_v + xp.asarray([math.inf, math.inf, 0.0], dtype=stop.dtype))


def clean_altitude(a):
    """Altimeter ranges (..., 1) m as the contract reads them: NaN -> 0 m (fail safe); +-inf stay (below /
    above any floor)."""
    xp = _xp(a)
    return xp.where(xp.isnan(a), 0.0, a)


def command_floor(lo, lift, altitude, min_altitude_m: float):
    """The lower bound (N, 3) of the command [H, P, V]: ``lo`` (3,) and, where the clean altitude (N, 1) is
    below ``min_altitude_m``, ``lo + lift`` (``lift`` = (0, -lo_P, 0) raises P's bound to 0).

    One comparison on the raw reading: for a floor above 0 m, ``altitude >= floor`` is False exactly where
    the clean altitude is below it (NaN reads as 0 m); at a floor of 0 m no reading is below it."""
    xp = _xp(altitude)
    if min_altitude_m > 0.0:
        return xp.where(altitude >= min_altitude_m, lo, lo + lift)
    return xp.where(altitude < min_altitude_m, lo + lift, lo)


def limit_command(command, lo, hi, lift, sonar, altitude, min_altitude_m: float, range_m: float, stop=None):
    """The command (N, 3) within its limits: at least ``lo`` (raised by the altitude floor when ``altitude``
    is given), at most ``hi`` (lowered by the stop envelope when ``stop`` = (deceleration, period, margin,
    beams, side angle, path half-width, path half-height): ``VehicleParams.stop``)."""
    xp = _xp(command)
    floor = lo if altitude is None else command_floor(lo, lift, altitude, min_altitude_m)
    ceiling = hi if stop is None else command_ceiling(hi, sonar, range_m, *stop)
    return xp.minimum(xp.maximum(command, floor), ceiling)


def remember_lost_echo(memory, d, speed, max_heading_rate_dps: float, length_m: float, period_s: float,
                       side_angle_deg: float, within_m: float):
    """Contract 5's memory (N, 2) of each side beam's echo (S1, S2): the travel in metres left before the echo it
    last read within S_c(V) (eq. 7: an echo it could turn into) and within ``within_m`` is astern of the vehicle,
    d cos(theta) + l; 0 when none is. ``memory`` is the previous period's, ``d`` the clean ranges (N, 5), ``speed``
    the clean |V| (N, 1)."""
    xp = _xp(d)
    side = d[:, :2]
    near = (side <= limit_distance(speed, max_heading_rate_dps, length_m)) & (side <= within_m)
    astern = side * math.cos(math.radians(side_angle_deg)) + length_m
    return xp.where(near, astern, xp.clip(memory - speed * period_s, 0.0, None))


def keep_off_lost_echo(h, memory, d, range_m: float):
    """The heading command H (N, 1) kept from turning towards a side echo still remembered (``memory`` > 0) while
    every beam reads open water (``d`` (N, 5) clean, all at D): the beams no longer see the obstacle it has just
    turned away from, which is not open water (S1 remembered: H <= 0; S2: H >= 0; both: H = 0)."""
    xp = _xp(d)
    nearest = d.min(axis=-1, keepdims=True) if xp is np else d.amin(dim=-1, keepdim=True)
    open_water = nearest >= range_m
    h = xp.where(open_water & (memory[:, :1] > 0.0), xp.clip(h, None, 0.0), h)
    return xp.where(open_water & (memory[:, 1:] > 0.0), xp.clip(h, 0.0, None), h)


def turn_off_side_echo(command, d, range_m: float, within, stuck_mps: float, max_turn_deg: float):
    """Contract 5's turn of a vehicle stopped by a side echo: where the commanded speed (``command`` (N, 3)) is at most
    ``stuck_mps``, S3 reads no echo and S1 or S2 reads one within the stop envelope's path (``d`` (N, 5) clean;
    ``within`` (2,) the side beams' ranges of ``stop_beams``), H is the full turn away from the nearer of the two
    (S1's: right, -``max_turn_deg``; S2's: left; the two as near: left, the rule base's tie-break). Stopped, the
    vehicle leaves only by turning, and a current carries it onto the echo while a half turn points it away; the
    command's other columns pass unchanged."""
    xp = _xp(d)
    h, v = command[:, :1], command[:, 2:3]
    s1, s2 = d[:, :1], d[:, 1:2]
    in_way_1, in_way_2 = s1 <= within[0], s2 <= within[1]
    left = in_way_1 & (~in_way_2 | (s1 < s2))  # S1's to avoid; as near as S2's: turn left, the rules' tie-break
    right = in_way_2 & ~left
    turn = (v <= stuck_mps) & (d[:, 2:3] >= range_m)
    h = xp.where(turn & left, -max_turn_deg, xp.where(turn & right, max_turn_deg, h))
    return xp.concatenate([h, command[:, 1:]], axis=1) if xp is np else xp.cat([h, command[:, 1:]], dim=1)


#: ``caution``'s ramp: the expert's evasion (H deg, P deg, V m/s) at which its bound holds in full
CAUTION_RAMP = (1.0, 1.0, 0.1)


def caution(command, reference, open_water, ramp):
    """The networks' command (N, 3) made at least as evasive as the reference rules' (``net.caution``).

    The reference (the expert rules) evades by e = reference - open_water, its command less the one it gives
    in open water for the same target angles and speed: a climb (e > 0 in P), a turn, a slowing (e < 0 in V).
    Where the command falls short of the reference's in the direction of e, it is moved towards the
    reference's, in full once |e| reaches ``ramp`` (per column, (3,); inf: the column is free) and in part
    below it, so that the law is continuous and holds nothing where the reference does not evade (open water):

        command + min(|e| / ramp, 1) * (max(reference - command, 0) if e > 0 else min(reference - command, 0))

    So learning may climb, turn and slow earlier or harder than its rules, never less than they do, and what
    it learns carries no loss of their evasion to a world it never flew."""
    xp = _xp(command)
    e, gap = reference - open_water, reference - command
    short = xp.where(e > 0, xp.clip(gap, 0.0, None), xp.clip(gap, None, 0.0))
    return command + xp.clip(xp.abs(e) / ramp, None, 1.0) * short
