"""What flies the commands: the plant of a batch, from ``VehicleParams.dynamics``, and mismatched plants.

A plant is ``reset(state)`` once with the batch's starting states, then ``step(state, command, current,
plane, hold_heading)`` once per control period (the signature of ``vehicle.step``); it returns the new
``VehicleState``. The controller's own limits stay those of the ``VehicleParams`` it was given: a plant
that differs from them is plant mismatch, which the fault sweep flies on purpose.
"""

from __future__ import annotations

import numpy as np

from fnn_torch.sim.remus import Remus100Plant
from fnn_torch.sim.vehicle import VehicleParams, VehicleState, command_columns, step, substeps


class Kinematic:
    """The default vehicle: the rate-limited kinematic point of ``vehicle.step``."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params

    def reset(self, state: VehicleState) -> None:
        pass

    def step(self, state: VehicleState, command, current=None, plane="free", hold_heading=None) -> VehicleState:
        return step(state, command, self.params, current=current, plane=plane, hold_heading=hold_heading)


class Lagged(Kinematic):
    """The kinematic point whose heading and pitch rates follow the commanded ones through a first-order lag
    of ``lag_s`` seconds, integrated at ``substep_s``."""

    def __init__(self, params: VehicleParams, lag_s: float, substep_s: float = 0.1) -> None:
        if not (np.isfinite(lag_s) and lag_s > 0):
            raise ValueError(f"Lagged: lag_s must be a finite number > 0, got {lag_s!r}")
        super().__init__(params)
        self.lag_s = float(lag_s)
        self.n_sub, sub_s = substeps(params.dt_s, substep_s)
        self.sub = params.replace(dt_s=sub_s)

    def reset(self, state: VehicleState) -> None:
        self.rate = np.zeros((len(state), 2))  # heading, pitch deg/s

    def step(self, state: VehicleState, command, current=None, plane="free", hold_heading=None) -> VehicleState:
        p = self.params
        h_cmd, p_cmd, v_cmd = command_columns(command, len(state))
        limit = np.array([p.max_heading_change_deg, p.max_pitch_change_deg])
        wanted = np.clip(np.column_stack([h_cmd, p_cmd]), -limit, limit) / p.dt_s
        keep = np.exp(-self.sub.dt_s / self.lag_s)
        for _ in range(self.n_sub):
            self.rate = wanted + (self.rate - wanted) * keep
            sub_command = np.column_stack([self.rate * self.sub.dt_s, v_cmd])
            state = step(state, sub_command, self.sub, current=current, plane=plane, hold_heading=hold_heading)
        return state


def make_plant(vehicle: VehicleParams):
    """The plant that ``vehicle.dynamics`` names, with ``vehicle``'s limits (and hull)."""
    if vehicle.dynamics == "remus100":
        return Remus100Plant(vehicle.model_hull, vehicle)
    return Kinematic(vehicle)
