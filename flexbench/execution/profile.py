"""Physics profiles on robot trials: what `matched`, `randomized` and `native` (flexbench.profiles) mean through an arm.

- matched: the full scene with the PhysicsSpec's physics; nothing else changes.
- native: the object loaded by the simulator's own URDF loader (`SceneSpec(mode="native")`); the arm is built
  exactly as in full mode (robots are matched: only the object's physics is native).
- randomized: each trial gets the draws the force-space evaluation gives the same episode (the same seed, the
  object at the same place among the evaluated objects of its joint type, trial t in its slot t; see `layout`),
  from the profile's own draw (`EpisodePhysics.draw`), so a robot trial and its force-space episode are paired.
  Moving mass, joint damping and Coulomb joint friction reach the object through `backend.set_physics`; the
  force actuation noise and the one-step latency act on the policy's force before it becomes an OSC target
  (`ActuatedPolicy`). Drawn but not applied: the handle point offset, which has no meaning with a grasp (the force
  acts where the pads hold the handle, chosen by the grasp proposals), and the state noise (axis tilt and hinge
  offset): the robot's state comes from the axis its probe estimated (flexbench.estimation), whose error is the
  real counterpart of what that noise imitates, so adding it would count the estimation error twice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.backends.base import Backend
from flexbench.backends.scene import Mode
from flexbench.envs.force_space import clip_force
from flexbench.learn.policy import Policy
from flexbench.objects.model import FlexJointType
from flexbench.profiles import EpisodePhysics, load_profile, set_drawn_physics

NOT_APPLIED = ("handle_offset", "axis_tilt", "axis_offset")  # drawn (the draw order is the env's), not applied


def scene_mode(profile: str) -> Mode:
    """The build mode of a robot scene under `profile`: the simulator's own URDF loading under native, else full."""
    return "native" if load_profile(profile).name == "native" else "full"


class TrialPhysics:
    """A profile on one object's `trials` robot trials under `seed`. `layout` = (position, count): the object is the
    position-th of `count` evaluated objects of its joint type, so its trials are the force-space evaluation's slots
    position * trials .. (position + 1) * trials - 1 of count * trials, and draw what those slots draw."""

    def __init__(self, profile: str, joint: str, trials: int, max_force: float, seed: int,
                 layout: tuple[int, int] = (0, 1)) -> None:
        position, count = layout
        if not 0 <= position < count:
            raise ValueError(f"layout: expected 0 <= position < count, got {layout}")
        self.max_force = max_force
        self.slots = np.arange(position * trials, (position + 1) * trials)
        self.physics = EpisodePhysics(load_profile(profile), joint, count * trials, max_force, seed)
        self.draws: dict[str, np.ndarray] = {}  # per trial, every parameter of the profile (empty unless randomized)
        if self.physics.profile.randomized:
            self.draws = {k: v[self.slots] for k, v in self.physics.draw(count * trials).items()}
            self.physics.start_actuation(self.slots, self.draws)

    def apply(self, backend: Backend) -> None:
        """Give object instance t of a built robot scene trial t's moving mass, damping and joint friction."""
        if self.draws:
            set_drawn_physics(backend, np.arange(len(self.slots)), self.draws)

    def policy(self, policy: Policy) -> Policy:
        """`policy` with the trials' force noise and latency on its forces (itself when nothing is randomized)."""
        return ActuatedPolicy(policy, self) if self.draws else policy


@dataclass
class ActuatedPolicy:
    """A policy whose forces get the trials' latency and actuation noise (EpisodePhysics.actuate, the force-space
    env's own step), then the force limit again, before the executor turns them into OSC targets."""

    inner: Policy
    trials: TrialPhysics

    @property
    def joint(self) -> FlexJointType | None:
        return self.inner.joint

    @property
    def max_force(self) -> float:
        return self.inner.max_force

    def act(self, states: np.ndarray) -> np.ndarray:
        physics, slots = self.trials.physics, self.trials.slots
        force = np.zeros((len(physics.latent), 3))
        force[slots] = self.inner.act(states)
        running = np.zeros(len(force), dtype=bool)
        running[slots] = True
        physics.actuate(force, running)
        return clip_force(force[slots], self.max_force)
