"""The vehicle's specification: its sonar layout and fault model, and its limits. Numpy only.

Both the simulator (``fnn_torch.sim``) and the networks (``fnn_torch.models``) are built from these, so they
live below both; ``fnn_torch.sim.sonar`` and ``fnn_torch.sim.vehicle`` re-export them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from fnn_torch import checks, contract
from fnn_torch.hull import Remus100

SONAR_NAMES = ("S1", "S2", "S3", "S4", "S5")


@dataclass(frozen=True)
class SonarConfig:
    """Beam layout and fault model of the five sonars and the altimeter (configs/sonar/*.yaml)."""

    range_m: float = 50.0  # D: maximum detection distance; no echo reads D
    side_angle_deg: float = 30.0  # theta between the forward beam and each of the four others (assumed)
    cone_half_angle_deg: float = 0.0  # > 0 samples each beam as a cone and reports the nearest echo
    cone_rays: int = 1  # rays per beam: the axis plus (cone_rays - 1) on the cone's rim
    noise_std_m: float = 0.0  # Gaussian range noise
    noise_without_echo: bool = False  # True: the noise also moves a beam without an echo (D + noise, clipped)
    dropout_prob: float = 0.0  # chance that a reading is lost (reads D)
    spurious_prob: float = 0.0  # chance of a spurious short echo
    spurious_max_m: float = 20.0  # spurious echoes are uniform in [0, spurious_max_m]
    altimeter_range_m: float = 100.0

    def __post_init__(self) -> None:
        checks.positive(self, "range_m", "altimeter_range_m", "spurious_max_m")
        checks.non_negative(self, "noise_std_m")
        checks.probability(self, "dropout_prob", "spurious_prob")
        if not 0 < self.side_angle_deg < 90:
            raise ValueError(f"SonarConfig.side_angle_deg must be in (0, 90), got {self.side_angle_deg!r}")
        if not 0 <= self.cone_half_angle_deg < 90:
            raise ValueError(
                f"SonarConfig.cone_half_angle_deg must be in [0, 90), got {self.cone_half_angle_deg!r}"
            )
        checks.integer(self, "cone_rays")
        checks.boolean(self, "noise_without_echo")

    @property
    def noisy(self) -> bool:
        return self.noise_std_m > 0 or self.dropout_prob > 0 or self.spurious_prob > 0


PLANES = ("horizontal", "vertical", "free")
#: what flies: the rate-limited kinematic point (the default), or a 6-DOF REMUS 100 with its autopilots
DYNAMICS = ("kinematic", "remus100")


@dataclass(frozen=True)
class VehicleParams:
    """Limits of the vehicle (configs/vehicle/kinematic.yaml)."""

    max_speed_mps: float = 4.0  # paper: speed range [0, 4] m/s
    min_speed_mps: float = 0.0
    # the rest are assumptions (the paper gives no value): README "Where each value comes from"
    max_accel_mps2: float = 0.5  # |dV/dt|
    # the deceleration the vehicle can count on (a reversed shaft, or drag alone; None: max_accel_mps2): the
    # kinematic plant slows at most this fast, and the stop envelope brakes with it
    brake_mps2: float | None = None
    min_steerage_mps: float = 0.0  # below this speed the vehicle cannot turn or pitch (fins); 0: it turns at rest
    max_heading_rate_dps: float = 10.0  # |H| per second; omega_max of R(V) = V / omega_max
    max_pitch_rate_dps: float = 10.0  # |P| per second
    max_pitch_deg: float = 30.0  # |pitch|
    length_m: float = 3.0  # l in eq. (7)
    radius_m: float = 1.0  # collision when the true clearance of the vehicle centre drops below this
    dt_s: float = 1.0  # control period
    min_altitude_m: float = 3.0  # below this altimeter reading the controller never pitches down (contract 2)
    # the stop envelope (on by default): V never exceeds what lets the vehicle stop stop_margin_m short of
    # the nearest echo of stop_beams (contract.nearest_echo: "path", "all" five, or "forward": S3)
    stop_envelope: bool = True
    stop_margin_m: float = 3.0
    stop_beams: str = "path"
    stop_width_m: float = 2.0  # path: an echo of S1 or S2 this close to the line of travel is in the vehicle's way
    # path: an echo of S4 or S5 this close above or below the line of travel is in the way. Taller than the width:
    # at its pitch limit the vehicle cannot steer its path further up or down, and an edge between S3 and S4 or S5
    # is in the beams' blind cone (README "The stop envelope")
    stop_height_m: float = 4.5
    dynamics: str = "kinematic"  # one of DYNAMICS; "remus100" flies fnn_torch.sim.remus
    hull: Remus100 | None = None  # the REMUS 100's parameters (None: Prestero's); only with "remus100"

    def stop(self, sonar: SonarConfig) -> tuple[float, float, float, str, float, float, float] | None:
        """The stop envelope's (deceleration, control period, margin, beams, side angle, path half-width, path
        half-height) with ``sonar``'s layout (``contract.command_ceiling``), or None when it is off."""
        if not self.stop_envelope:
            return None
        return (float(self.braking_mps2), float(self.dt_s), float(self.stop_margin_m), self.stop_beams,
                float(sonar.side_angle_deg), float(self.stop_width_m), float(self.stop_height_m))

    def __post_init__(self) -> None:
        checks.positive(self, "max_speed_mps", "max_accel_mps2", "max_heading_rate_dps", "max_pitch_rate_dps",
                        "max_pitch_deg", "length_m", "radius_m", "dt_s")
        checks.non_negative(self, "min_altitude_m", "stop_margin_m", "stop_width_m", "stop_height_m",
                            "min_steerage_mps")
        if self.brake_mps2 is not None:
            checks.positive(self, "brake_mps2")
        if not self.min_steerage_mps < self.max_speed_mps:
            raise ValueError(f"VehicleParams: min_steerage_mps must be below max_speed_mps ({self.max_speed_mps}), "
                             f"got {self.min_steerage_mps}")
        if self.stop_beams not in contract.STOP_BEAMS:
            raise ValueError(f"VehicleParams.stop_beams must be one of {contract.STOP_BEAMS}, got {self.stop_beams!r}")
        checks.one_of(self, "dynamics", DYNAMICS)
        if isinstance(self.hull, dict):  # as read back from JSON
            object.__setattr__(self, "hull", Remus100(**self.hull))
        if self.hull is not None and not isinstance(self.hull, Remus100):
            raise ValueError(f"VehicleParams.hull must be a Remus100 or None, got {self.hull!r}")
        if self.dynamics == "remus100":
            self.model_hull.check_period(self.dt_s)
        checks.boolean(self, "stop_envelope")
        if not 0 <= self.min_speed_mps <= self.max_speed_mps:
            raise ValueError(
                f"VehicleParams: need 0 <= min_speed_mps <= max_speed_mps, got {self.min_speed_mps}, "
                f"{self.max_speed_mps}"
            )
        if self.max_pitch_deg >= 90:
            raise ValueError(f"VehicleParams.max_pitch_deg must be < 90, got {self.max_pitch_deg}")

    @property
    def braking_mps2(self) -> float:
        """The deceleration the vehicle counts on: ``brake_mps2``, or ``max_accel_mps2`` when it is not given."""
        return float(self.max_accel_mps2 if self.brake_mps2 is None else self.brake_mps2)

    @property
    def model_hull(self) -> Remus100:
        """The REMUS 100 parameters this vehicle flies with (``hull``, or Prestero's)."""
        return self.hull or Remus100()

    @property
    def max_heading_change_deg(self) -> float:
        """Largest |H| the vehicle can fly in one control period."""
        return self.max_heading_rate_dps * self.dt_s

    @property
    def max_pitch_change_deg(self) -> float:
        """Largest |P| the vehicle can fly in one control period."""
        return self.max_pitch_rate_dps * self.dt_s

    def replace(self, **changes) -> VehicleParams:
        return replace(self, **changes)
