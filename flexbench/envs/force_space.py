"""ForceSpaceEnv: the FLEX training environment, batched over N env slots.

Each slot runs one episode at a time: an object of the joint type at a random yaw, a force point drawn from the
object's handle points, and a policy that outputs one world force |F| <= max_force per 0.05 s step.

Scene scheme: the backend holds one scene with, for every slot, one instance of each of the slot's candidate
objects, placed apart on a grid (instances never collide). A reset activates one candidate per slot; inactive
instances get a zero force and stay where they are. Every episode therefore sees a random training object without
rebuilding the scene; the price is that the simulator steps (slots x objects) instances.

State (paper layout, world frame): prismatic [h_p, p_t - p_0], revolute [h_r, v_t] with v_t the radial vector from
the ground-truth axis to the force point. With `frame="axis"` the state is rotated into the axis frame of
`flexbench.envs.frames` and the action is a force in that frame, rotated back before it is applied.

chi, the convergence measure, is the episode mean of sign(dq) cos(theta(F_t, dx_t)): the paper's cos(theta(a, dx))
signed by the joint's motion, as the paper's reward is. Unsigned, pushing a drawer shut would count as +1 (the
point moves along the force); signed, it is -1, a random policy scores about 0, and for a prismatic joint chi_t is
exactly cos(F, opening direction), "the fraction of force applied in the right direction".

The step path works on preallocated arrays with the slot axis first; `step` never resets: the caller resets the
slots it wants (`reset_slots`), so wrappers choose their own auto-reset semantics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, Sequence

import numpy as np

from flexbench.backends import SimConfig, make_backend
from flexbench.envs.frames import TINY, axis_frames, rotate, rotate_back
from flexbench.geometry import rotate_yaw, transform_points
from flexbench.envs.rewards import REWARD_VARIANTS, FlexCodeReward, step_reward
from flexbench.objects.model import ArticulatedObject, FlexJointType
from flexbench.profiles import EpisodePhysics, ProfileError, load_profile
from flexbench.records import STATE_DIM, EpisodeMeta, StepRecord  # STATE_DIM: the paper's state [h, second vector]

ACTION_DIM = 3  # a world (or axis-frame) force
MAX_FORCE = 5.0  # eta (N), the paper's force limit: the env's default and every built-in policy's


def clip_force(f: np.ndarray, max_force: float, out: np.ndarray | None = None) -> np.ndarray:
    """Rows of f (N, 3) scaled down to |F| <= max_force (into `out`, which may be `f` itself)."""
    scale = np.minimum(1.0, max_force / np.maximum(np.linalg.norm(f, axis=1), TINY))
    return np.multiply(f, scale[:, None], out=out)


class EnvConfigError(ValueError):
    """Bad force-space env settings or objects, as one readable line."""


@dataclass
class EnvConfig:
    """Settings of one force-space env; defaults follow the paper and the authors' code."""

    joint: FlexJointType = "prismatic"
    num_envs: int = 24
    episode_steps: int = 200  # 10 s at 20 Hz
    max_force: float = MAX_FORCE
    reward: Literal["paper", "flex-code"] = "paper"
    goal_reward: float = 1.0  # R_goal of the paper's reward
    flex_code: FlexCodeReward = field(default_factory=FlexCodeReward)
    success_fraction: float = 0.8
    terminate_on_success: bool = True  # the authors' code ends an episode on success
    frame: Literal["world", "axis"] = "axis"
    yaw_range: tuple[float, float] = (-math.pi, math.pi)
    initial_open: float = 0.0  # fraction of the joint range at reset
    gravity: bool = False
    profile: str = "matched"  # physics profile (flexbench.profiles): matched, randomized, native, or NAME_vN

    def check(self) -> None:
        """Raise EnvConfigError naming the first bad field."""
        if self.joint not in ("prismatic", "revolute"):
            raise EnvConfigError(f"joint: expected 'prismatic' or 'revolute', got {self.joint!r}")
        if self.reward not in REWARD_VARIANTS:
            raise EnvConfigError(f"reward: expected one of {', '.join(REWARD_VARIANTS)}, got {self.reward!r}")
        if self.frame not in ("world", "axis"):
            raise EnvConfigError(f"frame: expected 'world' or 'axis', got {self.frame!r}")
        if self.num_envs < 1:
            raise EnvConfigError(f"num_envs: expected >= 1, got {self.num_envs}")
        if self.episode_steps < 1:
            raise EnvConfigError(f"episode_steps: expected >= 1, got {self.episode_steps}")
        if not self.max_force > 0:
            raise EnvConfigError(f"max_force: expected > 0, got {self.max_force}")
        if not 0 < self.success_fraction <= 1:
            raise EnvConfigError(f"success_fraction: expected in (0, 1], got {self.success_fraction}")
        if not 0 <= self.initial_open < self.success_fraction:
            raise EnvConfigError(f"initial_open: expected in [0, success_fraction), got {self.initial_open}")
        lo, hi = self.yaw_range
        if not (-2 * math.pi <= lo <= hi <= 2 * math.pi):
            raise EnvConfigError(f"yaw_range: expected lo <= hi within [-2 pi, 2 pi], got {self.yaw_range}")
        try:
            load_profile(self.profile)
        except ProfileError as exc:
            raise EnvConfigError(f"profile: {exc}") from None


class EpisodeLog:
    """Every finished episode of an env, in growable arrays: chi, success, return, length, curriculum stage."""

    FIELDS = ("chi", "success", "ret", "length", "stage", "obj")

    def __init__(self) -> None:
        self.count = 0
        self._data = {k: np.zeros(1024) for k in self.FIELDS}

    def extend(self, **values: np.ndarray) -> None:
        n = len(values["chi"])
        if self.count + n > len(self._data["chi"]):
            size = max(2 * len(self._data["chi"]), self.count + n)
            for k, v in self._data.items():
                self._data[k] = np.concatenate([v, np.zeros(size - len(v))])
        for k in self.FIELDS:
            self._data[k][self.count : self.count + n] = values[k]
        self.count += n

    def __getattr__(self, name: str) -> np.ndarray:
        if name in EpisodeLog.FIELDS:
            return self._data[name][: self.count]
        raise AttributeError(name)

    def state_dict(self) -> dict[str, Any]:
        return {"count": self.count, **{k: v[: self.count].copy() for k, v in self._data.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.count = 0
        self._data = {k: np.zeros(max(1024, int(state["count"]))) for k in self.FIELDS}
        self.extend(**{k: np.asarray(state[k], dtype=np.float64) for k in self.FIELDS})


class EpisodeRecorder(Protocol):
    """What `ForceSpaceEnv.recorder` is called with (`flexbench.recording.McapRecorder` implements it): per slot,
    `begin_episode` at a reset, `log_initial` for the rows before the first force, `log_step` after every step with
    one `StepRecord` row per slot (positions in each episode's frame, `flexbench.records`), and `end_episodes` once
    per step for the slots whose episodes ended in it."""

    def begin_episode(self, instance: int, meta: EpisodeMeta) -> None: ...

    def log_initial(self, instances: np.ndarray, rows: StepRecord) -> None: ...

    def log_step(self, rows: StepRecord) -> None: ...

    def end_episodes(self, instances: np.ndarray, success: np.ndarray, chi: np.ndarray) -> None: ...


class ForceSpaceEnv:
    """N force-space episodes in one backend scene. Arrays returned by `step`/`reset` are views into preallocated
    buffers, valid until the next call; copy them to keep them."""

    def __init__(
        self,
        objects: Sequence[ArticulatedObject],
        config: EnvConfig | None = None,
        backend: str = "mujoco",
        slot_objects: Sequence[Sequence[int]] | None = None,
        seed: int = 0,
    ) -> None:
        """`backend` is a registered backend name (flexbench.backends; tests register doubles with
        `register_backend`), built here with the config's gravity; `slot_objects[s]` lists the indices into
        `objects` that slot s draws from (default: all of them)."""
        self.config = cfg = config or EnvConfig()
        cfg.check()
        self.objects = list(objects)
        self._check_objects()
        N, M = cfg.num_envs, len(self.objects)
        if slot_objects is None:
            slot_objects = [list(range(M))] * N
        if len(slot_objects) != N or any(len(s) == 0 or min(s) < 0 or max(s) >= M for s in slot_objects):
            raise EnvConfigError(f"slot_objects: expected {N} non-empty lists of indices in [0, {M})")
        self.recorder: EpisodeRecorder | None = None
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        self.physics = EpisodePhysics(load_profile(cfg.profile), cfg.joint, N, cfg.max_force, seed)
        self.yaw_range = tuple(cfg.yaw_range)
        self.stage = 0  # curriculum stage, recorded with every episode

        # Instances: slot s owns instances slot_start[s] .. slot_start[s] + slot_count[s] - 1.
        self.inst_obj = np.array([o for s in slot_objects for o in s], dtype=np.int64)
        counts = np.array([len(s) for s in slot_objects], dtype=np.int64)
        self.slot_count = counts
        self.slot_start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self._one_instance_per_slot = bool((counts == 1).all())  # then slot s is instance s for good
        self.num_instances = len(self.inst_obj)
        self.inst_pos = self._grid_positions(self.num_instances)
        if not isinstance(backend, str):
            raise EnvConfigError(f"backend: expected a registered backend name, got {type(backend).__name__}")
        self.backend = make_backend(backend, SimConfig(gravity=cfg.gravity))
        self.backend.build_scene(self.physics.scene([self.objects[o] for o in self.inst_obj],
                                                    np.c_[self.inst_pos, np.zeros(self.num_instances)]))

        # Per-object constants (object axis first).
        axes = [o.axis_in_base() for o in self.objects]
        self._obj_axis = np.array([a for a, _ in axes])
        self._obj_axis /= np.linalg.norm(self._obj_axis, axis=1, keepdims=True)
        self._obj_axis_point = np.array([p for _, p in axes])
        self._obj_lower = np.array([o.joint_range[0] for o in self.objects])
        self._obj_upper = np.array([o.joint_range[1] for o in self.objects])
        k_max = max(len(o.handle_points) for o in self.objects)
        self._obj_handles = np.zeros((M, k_max, 3))
        self._obj_handle_count = np.array([len(o.handle_points) for o in self.objects])
        for i, o in enumerate(self.objects):
            self._obj_handles[i, : len(o.handle_points)] = o.handle_points

        # Per-slot episode buffers.
        self.active = self.slot_start.copy()
        self.obj = self.inst_obj[self.active].copy()
        self.yaw = np.zeros(N)
        self.t = np.zeros(N, dtype=np.int64)  # the episode's step counter: it ends at t >= episode_steps
        self.t_start = np.zeros(N, dtype=np.int64)  # t's value at the episode's start (a caller may start it late)
        self.running = np.zeros(N, dtype=bool)
        self.episode_index = np.zeros(N, dtype=np.int64)
        self.episode_stage = np.zeros(N, dtype=np.int64)
        self.episodes_started = 0
        self.p_local = np.zeros((N, 3))
        self.h = np.zeros((N, 3))
        self.c = np.zeros((N, 3))
        self.p0 = np.zeros((N, 3))
        self.p = np.zeros((N, 3))
        self.q = np.zeros(N)
        self.lower = np.zeros(N)
        self.upper = np.zeros(N)
        self.success = np.zeros(N, dtype=bool)
        self.chi_sum = np.zeros(N)
        self.ret_sum = np.zeros(N)
        self.world_state = np.zeros((N, STATE_DIM))
        self.obs = np.zeros((N, STATE_DIM), dtype=np.float32)
        self.frame = np.zeros((N, 3, 3))
        self.frame[:] = np.eye(3)
        self.action = np.zeros((N, 3))  # the applied force in the state frame (clipped)
        self.force = np.zeros((N, 3))  # the applied force in the world
        self.reward = np.zeros(N)
        self._record = StepRecord.zeros(N)  # what the recorder gets; positions in the episode frame
        self._record_origin = np.zeros((N, 7))  # each slot's episode frame origin in the scene (x, y, z, then 0s)
        self._sim_version: str | None = None
        self.cos = np.zeros(N)  # sign(dq) cos(theta(F, dx)): the step's term of chi
        self.terminated = np.zeros(N, dtype=bool)
        self.truncated = np.zeros(N, dtype=bool)
        self.log = EpisodeLog()
        self._forces_all = np.zeros((self.num_instances, 3))
        self._points_all = np.zeros((self.num_instances, 3))
        self.env_steps = 0  # slot-steps taken (one per running slot per step)

    # ---- construction helpers -------------------------------------------------------------------------------
    def _check_objects(self) -> None:
        if not self.objects:
            raise EnvConfigError("objects: the env needs at least one object")
        for o in self.objects:
            if o.joint_type != self.config.joint:
                raise EnvConfigError(
                    f"{o.folder}: target joint {o.target_joint!r} is {o.joint_type}, the env trains {self.config.joint}"
                )
            lo, hi = o.joint_range
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                raise EnvConfigError(f"{o.folder}: target joint range ({lo}, {hi}) must be finite with upper > lower")
            if o.handle_points.ndim != 2 or o.handle_points.shape[1] != 3 or len(o.handle_points) == 0:
                raise EnvConfigError(f"{o.folder}: handle_points must be a non-empty (K, 3) array")

    def _grid_positions(self, n: int) -> np.ndarray:
        """Instance origins on a square grid, far enough apart that no two objects can touch at any yaw."""
        radius = max(float(np.linalg.norm(np.maximum(np.abs(o.bbox_min), np.abs(o.bbox_max)))) for o in self.objects)
        spacing = 2.0 * radius + 0.5
        side = int(math.ceil(math.sqrt(n)))
        i = np.arange(n)
        return np.c_[(i % side) * spacing, (i // side) * spacing, np.zeros(n)]

    # ---- properties -----------------------------------------------------------------------------------------
    @property
    def num_envs(self) -> int:
        return self.config.num_envs

    @property
    def joint(self) -> FlexJointType:
        return self.config.joint

    # ---- reset ----------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode in every slot; returns the observations (N, 6) float32."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.seed = seed
            self.physics.reseed(seed)
        self.reset_slots(np.arange(self.num_envs))
        return self.obs

    def reset_slots(self, slots: np.ndarray) -> None:
        """Start new episodes in `slots` (indices or a bool mask): object, yaw and force point drawn afresh."""
        slots = np.flatnonzero(slots) if slots.dtype == bool else np.asarray(slots, dtype=np.int64)
        n = len(slots)
        if n == 0:
            return
        rng = self.rng
        pick = (rng.random(n) * self.slot_count[slots]).astype(np.int64)
        inst = self.slot_start[slots] + pick
        obj = self.inst_obj[inst]
        lo, hi = self.yaw_range
        yaw = rng.uniform(lo, hi, n)
        handle = (rng.random(n) * self._obj_handle_count[obj]).astype(np.int64)
        self.active[slots], self.obj[slots], self.yaw[slots] = inst, obj, yaw
        self.p_local[slots] = self._obj_handles[obj, handle]
        self.lower[slots], self.upper[slots] = self._obj_lower[obj], self._obj_upper[obj]
        q0 = self.lower[slots] + self.config.initial_open * (self.upper[slots] - self.lower[slots])

        self.backend.set_base_poses(inst, np.c_[self.inst_pos[inst], yaw])
        self.backend.set_joint_state(inst, q0)
        self.h[slots] = rotate_yaw(yaw, self._obj_axis[obj])
        self.c[slots] = self.inst_pos[inst] + rotate_yaw(yaw, self._obj_axis_point[obj])
        self.physics.begin(slots, inst, self.backend, self.p_local, self.h, self.c)
        self.p[slots] = transform_points(self.backend.link_poses()[inst], self.p_local[slots])
        self.p0[slots] = self.p[slots]
        self.q[slots] = self.backend.joint_positions()[inst]
        self.t[slots] = 0
        self.t_start[slots] = 0
        self.running[slots] = True
        self.success[slots] = False
        self.chi_sum[slots] = 0.0
        self.ret_sum[slots] = 0.0
        self.episode_stage[slots] = self.stage
        self.episode_index[slots] = self.episodes_started + np.arange(n)
        self.episodes_started += n
        self._update_state(slots)
        if self.recorder is not None:
            self._record_begin(slots)

    # ---- step -----------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply `actions` (N, 3): forces in the state frame, clipped to |F| <= max_force. Returns the next
        observations (N, 6) float32, rewards (N,), terminated (success) and truncated (time limit), all (N,).
        Slots that are not running get no force and report zeros; `step` never resets a slot."""
        cfg = self.config
        a = self.action
        a[:] = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, ACTION_DIM)
        clip_force(a, cfg.max_force, out=a)
        a *= self.running[:, None]
        if cfg.frame == "axis":
            rotate_back(self.frame, a, out=self.force)
        else:
            self.force[:] = a
        if self.physics.actuate(self.force, self.running):
            clip_force(self.force, cfg.max_force, out=self.force)

        backend = self.backend
        self._forces_all.fill(0.0)
        self._forces_all[self.active] = self.force
        self._points_all[:] = backend.link_poses()[:, :3]
        self._points_all[self.active] = self.p
        backend.apply_force(self._forces_all, self._points_all)
        backend.step()

        p_new = transform_points(backend.link_poses()[self.active], self.p_local)
        dx = p_new - self.p
        q_new = backend.joint_positions()[self.active]
        dq = q_new - self.q
        self.p[:] = p_new
        self.q[:] = q_new

        fnorm = np.linalg.norm(self.force, axis=1)
        along = np.einsum("ni,ni->n", self.force, dx) / np.maximum(fnorm, TINY)
        np.divide(along, np.maximum(np.linalg.norm(dx, axis=1), TINY), out=self.cos)
        self.cos *= np.sign(dq) * self.running
        was_success = self.success
        success = (q_new - self.lower) >= cfg.success_fraction * (self.upper - self.lower)
        r = step_reward(cfg.reward, along, dq, success, was_success, cfg.goal_reward, cfg.flex_code)
        np.multiply(r, self.running, out=self.reward)
        np.logical_and(success, self.running, out=self.success)  # in place: was_success is not read after this

        self.t += self.running
        self.env_steps += int(self.running.sum())
        self.chi_sum += self.cos
        self.ret_sum += self.reward
        np.logical_and(self.success, cfg.terminate_on_success, out=self.terminated)
        np.logical_and(self.t >= cfg.episode_steps, ~self.terminated, out=self.truncated)
        self.truncated &= self.running
        self._update_state(None)
        if self.recorder is not None:
            self._record_step()

        done = self.terminated | self.truncated
        if done.any():
            self._finish(np.flatnonzero(done))
        return self.obs, self.reward, self.terminated, self.truncated

    def _finish(self, slots: np.ndarray) -> None:
        """Close the episodes of `slots`: log them and stop them (until `reset_slots`)."""
        length = self.t[slots] - self.t_start[slots]
        chi = self.chi_sum[slots] / np.maximum(length, 1)
        self.log.extend(
            chi=chi,
            success=self.success[slots],
            ret=self.ret_sum[slots],
            length=length,
            stage=self.episode_stage[slots],
            obj=self.obj[slots],
        )
        self.running[slots] = False
        if self.recorder is not None:
            self.recorder.end_episodes(slots, self.success[slots], chi)

    def _update_state(self, slots: np.ndarray | None) -> None:
        """Recompute the world state and the observation of `slots` (None: all) from h, c, p, p0."""
        sl = slice(None) if slots is None else slots
        h, p = self.h[sl], self.p[sl]
        ws = self.world_state
        ws[sl, :3] = h
        if self.config.joint == "prismatic":
            ws[sl, 3:] = p - self.p0[sl]
        else:
            r = p - self.c[sl]
            ws[sl, 3:] = r - np.sum(r * h, axis=1, keepdims=True) * h
        if self.config.frame == "axis":
            if slots is not None or self.config.joint == "revolute":  # a prismatic frame is fixed per episode
                self.frame[sl] = axis_frames(ws[sl], self.config.joint)
            R = self.frame[sl]
            self.obs[sl, :3] = rotate(R, ws[sl, :3])
            self.obs[sl, 3:] = rotate(R, ws[sl, 3:])
        else:
            self.obs[sl] = ws[sl]

    # ---- recording --------------------------------------------------------------------------------------------
    def _record_begin(self, slots: np.ndarray) -> None:
        """Open the episodes of `slots` on the recorder (their frame: the scene root, the object's base; its yaw goes
        into the metadata) and log their row 0."""
        backend = self.backend
        if self._sim_version is None:
            self._sim_version = backend.simulator_version()  # some backends read package metadata: slow
        for s in slots.tolist():
            o = self.objects[int(self.obj[s])]
            meta = EpisodeMeta(
                index=int(self.episode_index[s]),
                seed=int(self.seed),
                backend=backend.name,
                sim_version=self._sim_version,
                object_id=o.anno_id,
                category=o.category,
                joint_type=o.joint_type,
                origin=tuple(float(x) for x in self.inst_pos[self.active[s]]),
                object_pose=(0.0, 0.0, 0.0, float(self.yaw[s])),
            )
            self.recorder.begin_episode(s, meta)
        self._record_origin[slots, :3] = self.inst_pos[self.active[slots]]
        self.recorder.log_initial(slots, self._fill_record())

    def _record_step(self) -> None:
        """Log the step just taken (the recorder copies the rows: the env's buffers are passed as they are)."""
        self.recorder.log_step(self._fill_record())

    def _fill_record(self) -> StepRecord:
        """The step record of every slot, positions moved from the scene into each episode's frame (a translation
        by the slot's instance origin: the frame keeps the world's axes)."""
        rec, backend = self._record, self.backend
        np.multiply(self.t - self.t_start, backend.config.control_dt, out=rec.t)  # the episode's own time
        rec.state, rec.force, rec.reward, rec.q = self.world_state, self.force, self.reward, self.q
        rec.success, rec.active = self.success, self.running
        np.subtract(self.p, self._record_origin[:, :3], out=rec.point)
        if self._one_instance_per_slot:  # no gather: the recorder copies the backend's buffer itself
            rec.qd = backend.joint_velocities()
            np.subtract(backend.link_poses(), self._record_origin, out=rec.link_pose)
        else:
            backend.joint_velocities().take(self.active, out=rec.qd)  # the method: a third of np.take's call cost
            backend.link_poses().take(self.active, axis=0, out=rec.link_pose)
            rec.link_pose -= self._record_origin
        return rec  # the origin moves the position; its zeros leave the rotation as it is

    # ---- misc -----------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """What a resumed run needs: the RNG, the curriculum settings and the episode log (episodes restart)."""
        return {
            "rng": self.rng.bit_generator.state,
            "yaw_range": list(self.yaw_range),
            "stage": self.stage,
            "episodes_started": self.episodes_started,
            "env_steps": self.env_steps,
            "log": self.log.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.yaw_range = tuple(state["yaw_range"])
        self.stage = int(state["stage"])
        self.episodes_started = int(state["episodes_started"])
        self.env_steps = int(state["env_steps"])
        self.log.load_state_dict(state["log"])

    def close(self) -> None:
        self.backend.close()
