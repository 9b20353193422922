"""``DriftCorrection``: contract 4's first stage in numpy, for files that do not hold it (contracts 1 to 3).

A vehicle in a cross current that points its nose at the goal crabs: its course over ground lies off its
nose by atan2(v_left, v_forward), and it drifts off its line onto what its nose-pointing beams never see (the
end of a wall beside the track). Given the velocity over ground that a Doppler velocity log measures, the
stage takes the drift out of the target angles (``contract.correct_target``), so that the course points at
the goal and the nose turns into the current. A velocity that is unknown (NaN: no bottom lock) or too slow to
have a course corrects nothing. The stage goes in front of everything else: the hold never reads the target
angles, and the escape reads the corrected ones, as in the contract-4 graph (``export.stages``).
"""

from __future__ import annotations

import numpy as np

from fnn_torch import contract
from fnn_torch.runtime.hold import Stage, reset_wrapped


class DriftCorrection(Stage):
    """``command = stage(sonar, target_angle, speed[, altitude], velocity=None)``: the wrapped controller's
    command for the target angles less the drift (``velocity`` (N, 3) or (3,) m/s, body frame forward, left,
    up; None: unknown, the wrapped controller's own command)."""

    reads_velocity = True

    def __init__(self, controller, min_mps: float = contract.DRIFT_MIN_MPS,
                 max_deg: float = contract.DRIFT_MAX_DEG) -> None:
        for name, value in (("min_mps", min_mps), ("max_deg", max_deg)):
            if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
                raise ValueError(f"DriftCorrection: {name} must be a positive number, got {value!r}")
        self.controller, self.min_mps, self.max_deg = controller, float(min_mps), float(max_deg)

    @property
    def resets_alone(self) -> bool:  # as the wrapped controller: the stage itself keeps no state
        return bool(getattr(self.controller, "resets_alone", False))

    def reset(self, ctx=None) -> None:
        reset_wrapped(self.controller, ctx)

    def __call__(self, sonar, target_angle, speed, *altitude, velocity=None) -> np.ndarray:
        if velocity is not None:
            target = np.asarray(target_angle, dtype=float)
            v = np.asarray(velocity, dtype=float)
            want = (*target.shape[:-1], 3)
            if v.shape != want:
                raise ValueError(f"DriftCorrection: velocity must have shape {want} for target "
                                 f"angles of shape {target.shape}, got {v.shape}")
            target_angle = contract.correct_target(target, v, self.min_mps, self.max_deg)
        return self.controller(sonar, target_angle, speed, *altitude)
