"""The environments' observation and action: the controller contract's inputs and command as Boxes.

Observation (float32, 9), the inputs of a ``fnn_torch.controller/2`` file in order, as the simulator reads them:

=====  ==========  =====  =======================  ==========================================================
index  name        unit   range                    meaning
=====  ==========  =====  =======================  ==========================================================
0-4    S1..S5      m      [0, D]                   sonar ranges: S1 front-left, S2 front-right, S3 forward,
                                                   S4 forward-up, S5 forward-down; no echo reads D (50 m)
5      T_H         deg    [-180, 180]              the goal's bearing off the heading (eq. 4; + = to the left)
6      T_V         deg    [-180, 180]              the goal's elevation off the pitch (+ = above the nose)
7      V           m/s    [0, max_speed_mps]       current speed through the water
8      altitude    m      [0, altimeter_range_m]   the altimeter's range to what is below; none in range
                                                   reads the altimeter's range (100 m)
=====  ==========  =====  =======================  ==========================================================

Action (float32, 3), the contract's command: H, the heading change over the next control period (deg, + =
left) within +-``max_heading_change_deg``; P, the pitch change (deg, + = nose up) within
+-``max_pitch_change_deg``; V, the commanded speed (m/s) within [``min_speed_mps``, ``max_speed_mps``]. The
limits are ``VehicleParams``' (10 deg, 10 deg, 0-4 m/s by default). ``unit_box`` maps both to [-1, 1], as a
policy network prefers them, and the exported policy graph undoes it the same way.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from fnn_torch.sim.episode import Readings
from fnn_torch.sim.sonar import SONAR_NAMES, SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

OBSERVATION = (*SONAR_NAMES, "T_H", "T_V", "V", "altitude")
ACTION = ("H", "P", "V")


def observation_bounds(vehicle: VehicleParams, sonar: SonarConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (9,) of the observation, in the units of the module's table."""
    low = np.array([0.0] * 5 + [-180.0, -180.0, 0.0, 0.0], dtype=np.float32)
    high = np.array([sonar.range_m] * 5 + [180.0, 180.0, vehicle.max_speed_mps, sonar.altimeter_range_m],
                    dtype=np.float32)
    return low, high


def action_bounds(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) (3,) of the command H deg, P deg, V m/s: the vehicle's limits, as the networks have them."""
    low = np.array([-vehicle.max_heading_change_deg, -vehicle.max_pitch_change_deg, vehicle.min_speed_mps],
                   dtype=np.float32)
    high = np.array([vehicle.max_heading_change_deg, vehicle.max_pitch_change_deg, vehicle.max_speed_mps],
                    dtype=np.float32)
    return low, high


def observation_space(vehicle: VehicleParams, sonar: SonarConfig) -> spaces.Box:
    return spaces.Box(*observation_bounds(vehicle, sonar), dtype=np.float32)


def action_space(vehicle: VehicleParams) -> spaces.Box:
    return spaces.Box(*action_bounds(vehicle), dtype=np.float32)


def observe(readings: Readings, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The observation (N, 9) float32 of a period's ``Readings``, within [low, high] (the simulator's readings
    lie there already but for a plant's speed a little outside its range, which is clipped)."""
    r = readings
    obs = np.concatenate([r.sonar, r.target_angle, r.speed[:, None], r.altitude[:, None]], axis=1)
    return np.clip(obs, low, high).astype(np.float32)


def unit_box(low, high) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-width) of a Box: x -> (x - centre) / half maps it onto [-1, 1]."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    return (high + low) / 2.0, np.maximum((high - low) / 2.0, 1e-9)
