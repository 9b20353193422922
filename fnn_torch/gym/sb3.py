"""An adapter from ``AUVAvoidVectorEnv`` to stable-baselines3's ``VecEnv``, its spaces scaled onto [-1, 1].

SB3's ``VecEnv`` autoresets in the same step, as the vector environment does, so each step passes through as
it is: ``dones`` is terminated or truncated, and an ended flight's ``infos[i]`` holds its last observation
(``terminal_observation``), ``TimeLimit.truncated`` (True for a timeout, which SB3 bootstraps) and the
environment's ``info`` of that flight. With ``unit=True`` (default) the policy sees observations and gives
actions in [-1, 1] (``spaces.unit_box`` of each Box), as SB3's tips ask; the physical units are the
environment's. Needs stable-baselines3: ``pip install "fnn_torch[rl]"``.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as err:  # the extra is optional: say how to get it
    raise ImportError('fnn_torch.gym.sb3 needs stable-baselines3: pip install "fnn_torch[rl]"') from err

from fnn_torch.gym.spaces import unit_box
from fnn_torch.gym.vector import AUVAvoidVectorEnv


class SB3VecEnv(VecEnv):
    """``envs`` as an SB3 ``VecEnv`` (module docstring); ``seed`` seeds its first reset."""

    def __init__(self, envs: AUVAvoidVectorEnv, seed: int | None = None, unit: bool = True) -> None:
        self.envs, self.unit, self._seed = envs, unit, seed
        obs, act = envs.single_observation_space, envs.single_action_space
        self.obs_centre, self.obs_half = unit_box(obs.low, obs.high) if unit else (0.0, 1.0)
        self.act_centre, self.act_half = unit_box(act.low, act.high) if unit else (0.0, 1.0)
        if unit:
            obs = spaces.Box(-1.0, 1.0, obs.shape, dtype=np.float32)
            act = spaces.Box(-1.0, 1.0, act.shape, dtype=np.float32)
        self._actions = None
        super().__init__(envs.num_envs, obs, act)

    def physical(self, actions) -> np.ndarray:
        """The environment's action (N, 3) of the policy's (within its Box)."""
        a = np.asarray(actions, dtype=np.float64)
        if self.unit:
            a = self.act_centre + self.act_half * np.clip(a, -1.0, 1.0)
        return a

    def _obs(self, obs) -> np.ndarray:
        return ((np.asarray(obs, dtype=np.float64) - self.obs_centre) / self.obs_half).astype(np.float32)

    def reset(self) -> np.ndarray:
        seed = self._seed if self._seeds[0] is None else self._seeds[0]
        obs, _ = self.envs.reset(seed=seed)
        self._seed = None
        self._reset_seeds()
        return self._obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.envs.step(self.physical(self._actions))
        dones = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        if dones.any():
            final, last = info["final_obs"], info["final_info"]
            for i in np.flatnonzero(dones):
                infos[i] = {"terminal_observation": self._obs(final[i]),
                            "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                            **{k: v[i] for k, v in last.items() if not k.startswith("_")}}
        return self._obs(obs), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name: str, indices=None) -> list:
        return [getattr(self.envs, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        setattr(self.envs, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        return [getattr(self.envs, method_name)(*method_args, **method_kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))
