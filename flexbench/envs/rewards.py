"""The two reward variants of the force-space env, batched over instances (the paper's and the authors' code's).

- "paper": r = |dx| cos(theta(F, dx)) + 1[goal] R_goal when dq >= 0, else -|dx| cos(theta(F, dx)); dx is the force
  point's displacement over the step (m), so |dx| cos(theta) = F.dx / |F|.
- "flex-code": the authors' released code, as read for flexbench: sign(dq) |F.dx 1000| / |F|, plus
  1000 dq, +5 on the first success, +1 on every later successful step, -10 when the joint falls back below the
  success threshold, and a stall reward (-0.1 x 10 = -1) replacing all of it when |dq| < 7e-6. Constants live in
  `FlexCodeReward` so a reading of the code that differs is one override away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REWARD_VARIANTS = ("paper", "flex-code")


@dataclass(frozen=True)
class FlexCodeReward:
    """Constants of the authors' coded reward."""

    direction_gain: float = 1000.0
    dq_gain: float = 1000.0
    first_success: float = 5.0
    held_success: float = 1.0
    fall_back: float = -10.0
    stall_threshold: float = 7e-6
    stall_reward: float = -1.0


def paper_reward(along: np.ndarray, dq: np.ndarray, first_success: np.ndarray, goal_reward: float) -> np.ndarray:
    """`along` = F.dx / |F| (N,), `dq` joint change (N,), `first_success` the goal reached this step (N,) bool."""
    return np.where(dq >= 0.0, along + goal_reward * first_success, -along)


def flex_code_reward(
    along: np.ndarray,
    dq: np.ndarray,
    success: np.ndarray,
    was_success: np.ndarray,
    constants: FlexCodeReward,
) -> np.ndarray:
    """`success` now and `was_success` before this step (N,) bool; see the module docstring."""
    c = constants
    r = np.sign(dq) * np.abs(along) * c.direction_gain + c.dq_gain * dq
    r += np.where(success, np.where(was_success, c.held_success, c.first_success), 0.0)
    r += np.where(was_success & ~success, c.fall_back, 0.0)
    return np.where(np.abs(dq) < c.stall_threshold, c.stall_reward, r)


def step_reward(variant: str, along: np.ndarray, dq: np.ndarray, success: np.ndarray, was_success: np.ndarray,
                goal_reward: float, constants: FlexCodeReward) -> np.ndarray:
    """The step's reward (N,) of `variant` (one of REWARD_VARIANTS; arguments as in the two functions above)."""
    if variant == "paper":
        return paper_reward(along, dq, success & ~was_success, goal_reward)
    return flex_code_reward(along, dq, success, was_success, constants)
