"""Gymnasium environments over the batched simulator: ``fnn_torch/AUVAvoid-v0``, one vehicle or a vector of them.

    import gymnasium as gym
    import fnn_torch.gym  # registers the id
    env = gym.make("fnn_torch/AUVAvoid-v0", vehicle="remus100")
    envs = gym.make_vec("fnn_torch/AUVAvoid-v0", num_envs=256, vectorization_mode="vector_entry_point")

The observation is the controller contract's inputs, the action its command, the reward the closed-loop
objective's per-step terms (``fnn_torch.gym.spaces``, ``fnn_torch.gym.reward``; docs/gym.md). gymnasium is an
optional extra: ``pip install "fnn_torch[gym]"``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as err:  # the extra is optional: say how to get it
    raise ImportError('fnn_torch.gym needs gymnasium: pip install "fnn_torch[gym]"') from err

from fnn_torch.gym.env import AUVAvoidEnv
from fnn_torch.gym.vector import AUVAvoidVectorEnv

ENV_ID = "fnn_torch/AUVAvoid-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="fnn_torch.gym.env:AUVAvoidEnv",
                       vector_entry_point="fnn_torch.gym.vector:AUVAvoidVectorEnv")

__all__ = ["ENV_ID", "AUVAvoidEnv", "AUVAvoidVectorEnv"]
