"""``AUVAvoidVectorEnv``: N AUVs stepped together by the batched simulator, the ``gymnasium.vector.VectorEnv`` of
``gymnasium.make_vec("fnn_torch/AUVAvoid-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

Each sub-environment is one vehicle as in ``AUVAvoidEnv``; all N fly one ``sim.episode.Flight``, so a step
is one batched simulator period, not N. ``reset(seed=k)`` seeds the whole batch (every world draw and every
fault draw): the same k gives the same flights; a reset without a seed goes on with the next flights.
Sub-environment i's first flight is the one ``run_episodes`` flies as vehicle i of the same scenarios with the
same seed.

Autoreset: ``AutoresetMode.SAME_STEP``. When a flight ends, the same ``step`` starts the vehicle's next
flight and returns its first observation; the last observation and ``info`` of the ended flight are in
``infos["final_obs"]`` and ``infos["final_info"]`` (masks ``infos["_final_obs"]``, ``infos["_final_info"]``).
Same step, because the batch never idles: in NEXT_STEP mode a vehicle would spend a step without flying,
with its action ignored, while the others fly on; and it is the convention of stable-baselines3's
``VecEnv``, so the adapter (``fnn_torch.gym.sb3``) passes the steps through as they are.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fnn_torch.gym.fleet import Fleet
from fnn_torch.gym.spaces import action_space, observation_space
from fnn_torch.gym.worlds import Draws, settings


class AUVAvoidVectorEnv(VectorEnv):
    """N vehicles, autoreset in the same step (module docstring); ``info`` as ``Fleet.info``, one array each
    with its ``_key`` mask."""

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, **options) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"AUVAvoidVectorEnv: num_envs must be an integer >= 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.settings = settings(options)
        self._spaces()
        self.fleet: Fleet | None = None
        self.draws: Draws | None = None  # the flights, in order, kept from reset to reset

    def _spaces(self) -> None:
        self.single_observation_space = observation_space(self.settings.vehicle, self.settings.sonar)
        self.single_action_space = action_space(self.settings.vehicle)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            self.settings = settings(options, self.settings)
            self._spaces()
        flight_seed = int(self.np_random.integers(2**31 - 1)) if seed is None else int(seed)
        if self.draws is None or seed is not None or options:  # a seed starts the order of the flights again
            self.draws = Draws(self.settings, np.random.default_rng([flight_seed, 0xA0F]))
        self.fleet = Fleet(self.num_envs, self.settings, flight_seed, self.draws)
        return self.fleet.observation(), _masked(self.fleet.info())

    def step(self, actions):
        if self.fleet is None:
            raise RuntimeError("AUVAvoidVectorEnv.step before reset(): call reset() first")
        fleet = self.fleet
        rewards, terminated, truncated, obs = fleet.step(actions)
        infos = _masked(fleet.info())
        ended = terminated | truncated
        if ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)  # as gymnasium's own vector envs hold them
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i]
            final_info = {k: v for k, v in infos.items() if not k.startswith("_")}
            final_info |= {f"_{k}": ended.copy() for k in list(final_info)}
            fleet.restart(ended)
            obs = fleet.observation()
            infos = _masked(fleet.info()) | {"final_obs": final_obs, "_final_obs": ended.copy(),
                                             "final_info": final_info, "_final_info": ended.copy()}
        return obs, rewards, terminated, truncated, infos


def _masked(info: dict) -> dict:
    """A fleet's ``info`` with gymnasium's ``_key`` masks (every vehicle has every key)."""
    n = len(info["outcome"])
    return info | {f"_{k}": np.ones(n, dtype=bool) for k in info}
