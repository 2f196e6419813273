"""A torch Dataset of transitions from a flexbench recording, for offline RL or behaviour cloning."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from flexbench.datasets.episodes import McapEpisodes


class McapStepDataset(Dataset):
    """Transitions {state, action (= force), reward, next_state, done} of every episode, held as float32 tensors.

    Transition k of an episode pairs step k with step k + 1's state. The last step of an episode has no recorded
    successor: its next_state repeats its state and done is 1 (mask it out of any bootstrap)."""

    def __init__(self, episodes: McapEpisodes) -> None:
        states, actions, rewards, next_states, dones = [], [], [], [], []
        for episode in episodes:
            if len(episode) == 0:
                continue
            states.append(episode.state)
            actions.append(episode.force)
            rewards.append(episode.reward)
            next_states.append(np.concatenate([episode.state[1:], episode.state[-1:]]))
            done = np.zeros(len(episode))
            done[-1] = 1.0
            dones.append(done)
        def stack(parts: list[np.ndarray], width: int) -> torch.Tensor:
            data = np.concatenate(parts) if parts else np.zeros((0, width))
            return torch.as_tensor(data, dtype=torch.float32)
        self.state = stack(states, 6)
        self.action = stack(actions, 3)
        self.reward = stack(rewards, 1)
        self.next_state = stack(next_states, 6)
        self.done = stack(dones, 1)

    def __len__(self) -> int:
        return len(self.state)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"state": self.state[i], "action": self.action[i], "reward": self.reward[i],
                "next_state": self.next_state[i], "done": self.done[i]}
