"""``AUVAvoidEnv``: one AUV flying to its goal past obstacles, the ``gymnasium.Env`` of ``fnn_torch/AUVAvoid-v0``.

Observation, action and reward: ``fnn_torch.gym.spaces`` (the controller contract's inputs and command) and
``fnn_torch.gym.reward`` (the closed-loop objective per period). An episode is one flight: it terminates at
the goal or in a collision and is truncated at the scenario's time limit (160-200 s of the training worlds).
The settings (``fnn_torch.gym.worlds``: families or scenarios, faults, lag, vehicle, sonar, limits,
objective) are given to the constructor or to ``reset(options=...)``, which keeps them for later episodes.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np

from fnn_torch.gym.fleet import Fleet
from fnn_torch.gym.spaces import action_space, observation_space
from fnn_torch.gym.worlds import Draws, settings


class AUVAvoidEnv(gymnasium.Env):
    """One vehicle; ``reset(seed=k)`` gives the same world, faults and flight for the same k, and each reset
    without a seed the next flight (the next scenario of ``scenarios``, or a fresh world)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, **options) -> None:
        self.settings = settings(options)
        self.observation_space = observation_space(self.settings.vehicle, self.settings.sonar)
        self.action_space = action_space(self.settings.vehicle)
        self.fleet: Fleet | None = None
        self.draws: Draws | None = None  # the flights of the episodes, kept from reset to reset

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            self.settings = settings(options, self.settings)
            self.observation_space = observation_space(self.settings.vehicle, self.settings.sonar)
            self.action_space = action_space(self.settings.vehicle)
        if self.draws is None or seed is not None or options:  # a seed starts the order of the flights again
            self.draws = Draws(self.settings, np.random.default_rng(int(self.np_random.integers(2**31 - 1))))
        self.fleet = Fleet(1, self.settings, int(self.np_random.integers(2**31 - 1)), self.draws)
        return self.fleet.observation()[0], _one(self.fleet.info())

    def step(self, action):
        if self.fleet is None:
            raise RuntimeError("AUVAvoidEnv.step before reset(): call reset() first")
        if self.fleet.flight.done[0]:
            raise RuntimeError("AUVAvoidEnv.step after the episode ended: call reset()")
        reward, terminated, truncated, obs = self.fleet.step(np.asarray(action, dtype=np.float64)[None, :])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _one(self.fleet.info())


def _one(info: dict) -> dict:
    """The first vehicle's entries of a fleet's ``info``."""
    return {k: (v[0] if k != "position_m" else v[0].copy()) for k, v in info.items()}
