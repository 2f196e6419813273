"""The yaw curriculum and the convergence test.

chi = mean cos(theta(F_t, dx_t)) over an episode. A stage advances when the mean chi of the last `window` episodes
that started in it reaches `advance_chi` ("80 % of force applied in the right direction over 100 episodes"); a run
has converged when the same window at the LAST stage reaches `converge_chi` (0.75). A prismatic run has a single
stage, its yaw range; a revolute run walks (-0.25, 0.25) -> (-pi/2, 0) -> (-pi/2, pi/2) -> (-pi, 0) -> (-pi, pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexbench.envs.force_space import EpisodeLog

REVOLUTE_STAGES: tuple[tuple[float, float], ...] = (
    (-0.25, 0.25),
    (-math.pi / 2, 0.0),
    (-math.pi / 2, math.pi / 2),
    (-math.pi, 0.0),
    (-math.pi, math.pi),
)
FULL_YAW: tuple[tuple[float, float], ...] = ((-math.pi, math.pi),)
# Under randomized physics a run first learns at matched physics, then at half and full randomization strength
# (flexbench.profiles.EpisodePhysics.strength): Coulomb friction makes small pushes move nothing, and a policy that
# starts from there rarely finds the opening direction. A prismatic run does so at full yaw; a revolute run ramps
# the strength over its first yaw stages (its first stage at full strength took 33k of a run's 54k env steps on
# MuJoCo, and a PyBullet seed stayed there past the leaderboard's 120 s cap).
RANDOMIZED_PRISMATIC_STAGES = FULL_YAW * 3
RANDOMIZED_PRISMATIC_STRENGTHS = (0.0, 0.5, 1.0)
RANDOMIZED_REVOLUTE_STRENGTHS = (0.0, 0.5, 1.0, 1.0, 1.0)  # per REVOLUTE_STAGES stage


@dataclass
class CurriculumConfig:
    stages: tuple[tuple[float, float], ...] = FULL_YAW
    strengths: tuple[float, ...] = ()  # randomization strength per stage (empty: 1 at every stage)
    window: int = 100
    advance_chi: float = 0.8
    converge_chi: float = 0.75


@dataclass
class Curriculum:
    """Tracks the stage, reads the env's episode log, and says when to advance and when training has converged."""

    config: CurriculumConfig = field(default_factory=CurriculumConfig)
    stage: int = 0
    converged: bool = False
    stage_log_start: int = 0  # episode-log index at which the current stage began
    history: list[dict[str, float]] = field(default_factory=list)  # one record per advance

    @property
    def yaw_range(self) -> tuple[float, float]:
        return self.config.stages[self.stage]

    @property
    def strength(self) -> float:
        return self.config.strengths[self.stage] if self.config.strengths else 1.0

    @property
    def last_stage(self) -> bool:
        return self.stage == len(self.config.stages) - 1

    def window_chi(self, log: EpisodeLog) -> float:
        """Mean chi of the last `window` episodes of the current stage (nan until there are that many)."""
        stage = log.stage[self.stage_log_start :]
        chi = log.chi[self.stage_log_start :][stage == self.stage]
        return float(chi[-self.config.window :].mean()) if len(chi) >= self.config.window else float("nan")

    def update(self, log: EpisodeLog, env_steps: int) -> bool:
        """Advance or declare convergence from the log; True when the stage changed."""
        if self.converged:
            return False
        chi = self.window_chi(log)
        if np.isnan(chi):
            return False
        if self.last_stage:
            self.converged = chi >= self.config.converge_chi
            return False
        if chi >= self.config.advance_chi:
            self.history.append({"stage": self.stage, "chi": chi, "episodes": log.count, "env_steps": env_steps})
            self.stage += 1
            self.stage_log_start = log.count
            return True
        return False

    def state_dict(self) -> dict[str, Any]:
        return {"stage": self.stage, "converged": self.converged, "stage_log_start": self.stage_log_start,
                "history": list(self.history)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stage, self.converged = int(state["stage"]), bool(state["converged"])
        self.stage_log_start = int(state["stage_log_start"])
        self.history = list(state["history"])
