"""`flexbench/RobotExecution-v0`: the robot executor (flexbench.execution) as a gymnasium env, one trial at a time,
with the agent in the place of the executor's force policy.

- reset(): a new robot scene (one arm, one of the env's objects, drawn uniformly, at a yaw drawn from the
  executor's range for its joint type) and the executor's grasp, probe and estimate phases. A trial that fails
  there (no reachable grasp, the grasp lost, the wrong joint type estimated, a simulator error) is redrawn, up to
  `max_resets` scenes; if all fail, reset raises RobotResetError naming each scene's failure. info["reset_failures"]
  lists the failures of the scenes redrawn before the one returned (an RL loop can count them, or ignore them).
- Observation: the policy phase's 6-D state on the ESTIMATED joint ([h, radial vector] revolute, [h, p - p0]
  prismatic, at the TCP), the force-space env's state and space (float32); in the axis frame (flexbench.envs.frames)
  by default, as ForceSpace-v0, so an agent trained there acts here unchanged. A trial that stopped shows the
  executor's IDLE_STATE.
- Action: a force (the same Box as ForceSpace-v0), |F| clipped to max_force, in the observation's frame; each
  step is one executor policy step (the force turned into an OSC target ahead of the TCP, 25 OSC substeps).
- Reward: ForceSpace's (flexbench.envs.rewards, either variant) on the TCP's displacement and the joint's change.
- terminated: success (the joint past success_fraction of its range), or the trial failed during the policy phase
  (the grasp lost, an unstable arm: info["failure"] says which; no later state exists); truncated: episode_steps.
- info: success / is_success, open_fraction (of the target joint's range), failure ("" while the trial runs or
  after a success; "timeout" at truncation), grasp_drift (m of the TCP from its grasp point across the handle).
- render_mode="rgb_array": the scene with the arm (flexbench.render), the robot scene's camera.
Only the matched profile is run (the env builds the executor's matched scenes); any other is refused in one line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import gymnasium
import numpy as np

from flexbench.backends import BackendError, load_backend
from flexbench.backends.base import Backend
from flexbench.estimation import set_open_fraction
from flexbench.envs.force_space import MAX_FORCE, EnvConfigError, clip_force
from flexbench.envs.frames import TINY, axis_frames, rotate, rotate_back
from flexbench.envs.gym import RENDER_MODES, _check_render_mode, _spaces, env_config, env_objects
from flexbench.envs.rewards import REWARD_VARIANTS, FlexCodeReward, step_reward
from flexbench.execution.executor import GRASP_MODES, ExecConfig, Execution, build_robot_scene, draw_yaws
from flexbench.objects.model import ArticulatedObject, FlexJointType
from flexbench.objects.splits import DEFAULT_MANIFEST
from flexbench.profiles import ProfileError, load_profile
from flexbench.render import Renderer, make_renderer


class RobotResetError(RuntimeError):
    """Every scene a reset drew failed before the policy phase (the message lists each failure)."""


@dataclass
class RobotEnvConfig:
    """Settings of one robot-execution env: the executor's (robot, grasp mode, step budgets, yaw range) and the
    force-space env's (joint type, frame, reward, force bound, success fraction)."""

    robot: str = "panda"
    joint: FlexJointType = "prismatic"
    grasp: str = "grasp"
    profile: str = "matched"
    frame: Literal["world", "axis"] = "axis"
    reward: Literal["paper", "flex-code"] = "paper"
    goal_reward: float = 1.0
    flex_code: FlexCodeReward = field(default_factory=FlexCodeReward)
    max_force: float = MAX_FORCE
    episode_steps: int = 200
    success_fraction: float = 0.8
    start_open: float = 0.0
    probe_steps: int = 40
    yaw_range: tuple[float, float] | None = None  # None: the executor's range for the joint type
    max_resets: int = 5

    def exec_config(self, backend: str, seed: int = 0) -> ExecConfig:
        """The executor's settings for one trial."""
        return ExecConfig(robot=self.robot, backend=backend, grasp=self.grasp, trials=1, seed=seed,
                          start_open=self.start_open, episode_steps=self.episode_steps,
                          success_fraction=self.success_fraction, probe_steps=self.probe_steps,
                          yaw_range=self.yaw_range)

    def check(self) -> None:
        """Raise EnvConfigError naming the first bad field."""
        try:
            profile = load_profile(self.profile)
        except ProfileError as exc:
            raise EnvConfigError(f"profile: {exc}") from None
        if profile.name != "matched":
            raise EnvConfigError(f"profile: RobotExecution-v0 runs the matched profile only, got {self.profile!r}")
        if self.joint not in ("prismatic", "revolute"):
            raise EnvConfigError(f"joint: expected 'prismatic' or 'revolute', got {self.joint!r}")
        if self.frame not in ("world", "axis"):
            raise EnvConfigError(f"frame: expected 'world' or 'axis', got {self.frame!r}")
        if self.reward not in REWARD_VARIANTS:
            raise EnvConfigError(f"reward: expected one of {', '.join(REWARD_VARIANTS)}, got {self.reward!r}")
        if self.grasp not in GRASP_MODES:
            raise EnvConfigError(f"grasp: expected one of {', '.join(GRASP_MODES)}, got {self.grasp!r}")
        if not self.max_force > 0:
            raise EnvConfigError(f"max_force: expected > 0, got {self.max_force}")
        if self.max_resets < 1:
            raise EnvConfigError(f"max_resets: expected >= 1, got {self.max_resets}")
        try:
            self.exec_config("mujoco").check()
        except ValueError as exc:
            raise EnvConfigError(str(exc)) from None


class RobotExecutionEnv(gymnasium.Env):
    """One robot-execution trial at a time (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 20}

    def __init__(self, objects: Sequence[ArticulatedObject], config: RobotEnvConfig | None = None,
                 backend: str = "mujoco", render_mode: str | None = None) -> None:
        _check_render_mode(render_mode)
        self.config = cfg = config or RobotEnvConfig()
        cfg.check()
        self.objects = list(objects)
        if not self.objects:
            raise EnvConfigError("objects: the env needs at least one object")
        for o in self.objects:
            if o.joint_type != cfg.joint:
                raise EnvConfigError(f"{o.folder}: target joint {o.target_joint!r} is {o.joint_type}, the env runs {cfg.joint}")
        load_backend(backend)  # an unknown backend is a BackendError here, not at the first reset
        self.backend_name = backend
        self.observation_space, self.action_space = _spaces(cfg)
        self.render_mode = render_mode
        self.scene: Backend | None = None
        self.run: Execution | None = None
        self._renderer: Renderer | None = None
        self._frame = np.eye(3)[None]  # world -> observation frame of the current state
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        cfg, failures = self.config, []
        for _ in range(cfg.max_resets):
            self._close_scene()
            index = int(self.np_random.integers(len(self.objects)))
            obj, config = self.objects[index], cfg.exec_config(self.backend_name, int(self.np_random.integers(2**31)))
            yaw = draw_yaws(obj.joint_type, config, index)
            try:
                self.scene = build_robot_scene(obj, config, yaw)
                self.run = Execution(self.scene, None, config)  # no policy: the agent acts
                set_open_fraction(self.scene, cfg.start_open)
                self.run.grasp()
                axes, origins = self.run.estimate()
            except BackendError as exc:
                failures.append(f"sim_error: {exc}")
                continue
            if self.run.active[0]:
                self.run.start_policy(axes, origins)
                self.t = 0
                info = {"reset_failures": failures, "object": obj.anno_id, "yaw": float(yaw[0])}
                return self._observe(), {**info, **self._info()}
            failures.append(self.run.failure[0])
        self._close_scene()
        raise RobotResetError(f"{cfg.max_resets} robot scene(s) in a row failed before the policy phase: "
                              f"{'; '.join(failures)}")

    def step(self, action: np.ndarray):
        run, cfg = self._require_run(), self.config
        a = clip_force(np.asarray(action, dtype=np.float64).reshape(1, 3), cfg.max_force)
        force = rotate_back(self._frame, a) if cfg.frame == "axis" else a
        was_success = run.success.copy()
        dx, dq = run.policy_step(force)
        self.t += 1
        along = np.einsum("ni,ni->n", force, dx) / np.maximum(np.linalg.norm(force, axis=1), TINY)
        reward = step_reward(cfg.reward, along, dq, run.success, was_success, cfg.goal_reward, cfg.flex_code)
        terminated = bool(run.success[0] or not run.active[0])
        truncated = not terminated and self.t >= cfg.episode_steps
        info = self._info()
        if truncated:
            info["failure"] = "timeout"
        return self._observe(), float(reward[0]), terminated, truncated, info

    def _require_run(self) -> Execution:
        if self.run is None:
            raise gymnasium.error.ResetNeeded("RobotExecution-v0: call reset() before step()")
        return self.run

    def _observe(self) -> np.ndarray:
        """The 6-D state in the env's frame (float32), remembering the frame for the next action."""
        state = self.run.observe()
        if self.config.frame == "world":
            return state[0].astype(np.float32)
        self._frame = axis_frames(state, self.config.joint)
        return np.concatenate([rotate(self._frame, state[:, :3]), rotate(self._frame, state[:, 3:])], axis=1)[0].astype(np.float32)

    def _info(self) -> dict[str, Any]:
        run = self.run
        success = bool(run.success[0])
        return {"success": success, "is_success": success, "open_fraction": float(run.open_fraction()[0]),
                "failure": run.failure[0], "grasp_drift": float(run.grasp_drift()[0])}

    def render(self) -> np.ndarray | None:
        """The scene with the arm as an (H, W, 3) uint8 picture in rgb_array mode (None without a render mode)."""
        if self.render_mode != "rgb_array":
            return None
        if self.scene is None:
            raise gymnasium.error.ResetNeeded("RobotExecution-v0: call reset() before render()")
        if self._renderer is None:
            self._renderer = make_renderer(self.scene, 0)
        return self._renderer.render()

    def _close_scene(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        if self.scene is not None:
            self.scene.close()
        self.scene = self.run = self._renderer = None

    def close(self) -> None:
        self._close_scene()


def make_robot_env(backend: str = "mujoco", robot: str = "panda", joint: str = "prismatic", objects=None,
                   split: str = "train", manifest: str | os.PathLike = DEFAULT_MANIFEST, profile: str = "matched",
                   grasp: str = "grasp", render_mode: str | None = None, **config: Any) -> RobotExecutionEnv:
    """`gymnasium.make("flexbench/RobotExecution-v0", ...)`: one robot-execution env; other RobotEnvConfig fields
    as keywords."""
    cfg = env_config(RobotEnvConfig, robot=robot, joint=joint, profile=profile, grasp=grasp, **config)
    return RobotExecutionEnv(env_objects(joint, objects, split, manifest), cfg, backend, render_mode)
