"""rsl-rl-lib 5.5.1 VecEnv adapter for ForceSpaceEnv: torch in, torch out, auto-reset inside `step`.

The policy's action is a force in units of max_force (so a unit-std Gaussian explores about one max force); the env
clips it to |F| <= max_force. Observations are the group "policy"; `extras["time_outs"]` marks time-limit ends so
PPO bootstraps them. `on_done` (optional) runs after slots were reset, e.g. to advance a curriculum.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from flexbench.envs.force_space import ACTION_DIM, ForceSpaceEnv


class RslRlVecEnv(VecEnv):
    """ForceSpaceEnv seen as an rsl-rl VecEnv (CPU tensors)."""

    def __init__(self, env: ForceSpaceEnv, on_done: Callable[[], None] | None = None) -> None:
        self.env = env
        self.on_done = on_done
        self.num_envs = env.num_envs
        self.num_actions = ACTION_DIM
        self.max_episode_length = env.config.episode_steps
        self.episode_length_buf = torch.zeros(env.num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = dataclasses.asdict(env.config)
        self._scale = env.config.max_force
        if not env.running.all():
            env.reset_slots(~env.running)

    def get_observations(self) -> TensorDict:
        return TensorDict({"policy": torch.from_numpy(self.env.obs.copy())}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        env = self.env
        _, reward, terminated, truncated = env.step(actions.detach().cpu().double().numpy() * self._scale)
        rewards = torch.from_numpy(reward.astype(np.float32))
        done = terminated | truncated
        extras = {"time_outs": torch.from_numpy(truncated.copy())}
        if done.any():
            env.reset_slots(done)
            if self.on_done is not None:
                self.on_done()
        self.episode_length_buf = torch.from_numpy(env.t.copy())
        return self.get_observations(), rewards, torch.from_numpy(done.astype(np.int64)), extras
