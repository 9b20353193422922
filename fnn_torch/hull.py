"""The REMUS 100 hull: the published parameters of its 6-DOF model and of its autopilots. Numpy-free.

The hydrodynamic coefficients are Prestero's (2001, "Verification of a six-degree of freedom simulation
model for the REMUS autonomous underwater vehicle", MIT/WHOI), in his notation and units (body axes:
x forward, y starboard, z down; origin at the centre of buoyancy). Two values are this project's:

- ``Y_vv``: a transcription of Prestero's table lists -1.31e3 kg/m; the hull is axisymmetric and ``Z_ww``
  is -1.31e2, so ``Y_vv`` is taken equal to it.
- the buoyancy equals the weight (Prestero's vehicle was 7 N light), so straight and level at any speed is
  an equilibrium; ``net_buoyancy_n`` sets another value.

The propeller is Prestero's quasi-steady one (3.86 N of thrust and -0.543 N m of torque at 1500 rpm), taken
as proportional to n|n| at every shaft speed; the shaft limit of 2400 rpm is an assumption that gives a top
speed near the 2.5 m/s (5 kn) of the vehicle's data sheet. Fin limits, fin and shaft lags and the autopilot
gains are this project's (README, "The REMUS 100 model").
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from fnn_torch import checks

G = 9.81  # m/s^2


@dataclass(frozen=True)
class Remus100:
    """Mass, inertia, hydrodynamic derivatives, actuators and autopilot of a REMUS 100 (SI units)."""

    # rigid body
    mass_kg: float = 30.48  # a weight of 299 N
    net_buoyancy_n: float = 0.0  # buoyancy minus weight (Prestero's vehicle: +7 N)
    z_g_m: float = 0.0196  # centre of gravity below the centre of buoyancy
    i_xx: float = 0.177  # kg m^2
    i_yy: float = 3.45
    i_zz: float = 3.45
    # added mass (kg, kg m, kg m^2)
    x_udot: float = -0.93
    y_vdot: float = -35.5
    z_wdot: float = -35.5
    k_pdot: float = -0.0704
    m_qdot: float = -4.88
    n_rdot: float = -4.88
    y_rdot: float = 1.93
    z_qdot: float = -1.93
    m_wdot: float = -1.93
    n_vdot: float = 1.93
    # axial drag, cross-flow drag, roll drag
    x_uu: float = -1.62
    y_vv: float = -131.0
    y_rr: float = 0.632
    z_ww: float = -131.0
    z_qq: float = -0.632
    m_ww: float = 3.18
    m_qq: float = -188.0
    n_vv: float = -3.18
    n_rr: float = -94.0
    k_pp: float = -0.130
    # body lift, Munk moment and the added-mass cross terms
    y_uv: float = -28.6
    z_uw: float = -28.6
    m_uw: float = 24.0
    n_uv: float = -24.0
    y_ur: float = 5.22
    z_uq: float = -5.22
    m_uq: float = -2.0
    n_ur: float = -2.0
    x_wq: float = -35.5
    x_qq: float = -1.93
    x_vr: float = 35.5
    x_rr: float = -1.93
    y_wp: float = 35.5
    y_pq: float = 1.93
    z_vp: float = -35.5
    z_rp: float = 1.93
    m_rp: float = 4.86
    m_vp: float = -1.93
    n_pq: float = -4.86
    n_wp: float = -1.93
    # fins (per rad): rudder and stern planes
    y_uudr: float = 9.64
    n_uudr: float = -6.15
    z_uuds: float = -9.64
    m_uuds: float = -6.15
    # propeller: thrust and torque at a reference shaft speed, scaled with n|n|
    thrust_ref_n: float = 3.86
    torque_ref_nm: float = -0.543
    rpm_ref: float = 1500.0
    # actuators (assumed)
    fin_max_deg: float = 15.0  # fin lift is linear below stall
    fin_rate_dps: float = 60.0
    fin_lag_s: float = 0.1
    rpm_max: float = 2400.0
    rpm_lag_s: float = 0.5
    reverse: bool = True  # the shaft may turn backwards, to brake
    # integration
    substep_s: float = 0.05
    # autopilots (assumed): fin angle per rad of attitude error and per rad/s of rate error. Fin moments and
    # the hull's own moments both grow with u|u|, so gains independent of speed keep the loops' damping.
    max_pitch_deg: float = 30.0
    attitude_gain: float = 6.0
    rate_gain: float = 2.5
    depth_gain_rad_per_m: float = 0.05  # pitch demand per metre off the held depth (horizontal plane)
    speed_lag_s: float = 1.0  # the speed loop asks for the thrust that closes the speed error in this time
    steerage_mps: float = 0.3  # the trim fin angle against the restoring moment is computed at >= this speed
    windup_periods: float = 2.0  # the demanded attitude stays within this many periods' largest change (< 90 deg)

    def __post_init__(self) -> None:
        checks.positive(self, "mass_kg", "i_xx", "i_yy", "i_zz", "thrust_ref_n",
                        "rpm_ref", "fin_max_deg", "fin_rate_dps", "rpm_max", "substep_s", "max_pitch_deg",
                        "attitude_gain", "rate_gain", "speed_lag_s", "steerage_mps", "windup_periods")
        checks.non_negative(self, "z_g_m", "fin_lag_s", "rpm_lag_s", "depth_gain_rad_per_m")
        numbers = [f.name for f in fields(self) if f.name != "reverse"]
        checks.finite(self, *numbers)
        for name in ("x_udot", "y_vdot", "z_wdot", "k_pdot", "m_qdot", "n_rdot", "x_uu", "y_vv", "z_ww",
                     "m_qq", "n_rr", "k_pp"):
            if getattr(self, name) > 0:  # added mass adds inertia; drag takes energy out
                raise ValueError(f"Remus100.{name} must be <= 0, got {getattr(self, name)!r}")
        if self.fin_max_deg >= 45:
            raise ValueError(f"Remus100.fin_max_deg must be < 45 (a fin stalls long before), got {self.fin_max_deg}")
        if self.max_pitch_deg >= 90:
            raise ValueError(f"Remus100.max_pitch_deg must be < 90, got {self.max_pitch_deg}")
        if not isinstance(self.reverse, bool):
            raise ValueError(f"Remus100.reverse must be true or false, got {self.reverse!r}")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * G

    @property
    def buoyancy_n(self) -> float:
        return self.weight_n + self.net_buoyancy_n

    def check_period(self, dt_s: float) -> None:
        """Refuse a sub-step longer than the control period ``dt_s``."""
        if self.substep_s > dt_s:
            raise ValueError(f"Remus100.substep_s ({self.substep_s} s) must not exceed the control period "
                             f"VehicleParams.dt_s ({dt_s} s)")
