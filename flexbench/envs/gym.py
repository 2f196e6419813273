"""Gymnasium faces of ForceSpaceEnv: a single-instance `gymnasium.Env` and a batched `gymnasium.vector.VectorEnv`,
and the factories behind the registered id `flexbench/ForceSpace-v0` (`gymnasium.make` / `gymnasium.make_vec`).

Observations are the 6-D state (float32) in the env's frame; actions are forces in the same frame, |F| clipped to
max_force (the Box bounds each component by max_force). Both envs render (`render_mode="rgb_array"`) through the
backend's renderer (flexbench.render), one picture per slot.

The vector env offers gymnasium's three autoreset modes (`autoreset_mode=`):
- NEXT_STEP (gymnasium's default): a finished slot restarts on the next `step`, which ignores its action and
  returns its first observation with reward 0;
- SAME_STEP: it restarts in the step that ends it; its last observation is its row of infos["final_obs"] and
  its episode's infos (success, is_success, chi) are in infos["final_info"], valid where infos["_final_obs"];
- DISABLED: it stays finished (no force, reward 0) until `reset(options={"reset_mask": mask})`.
Every step's infos hold `success` and `is_success` (the slot's joint is past the success fraction) for every
slot, and `chi` (the episode's mean signed force alignment) where an episode ended; each with its `_key` mask.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from flexbench.envs.force_space import ACTION_DIM, STATE_DIM, EnvConfig, EnvConfigError, ForceSpaceEnv
from flexbench.objects.loader import load_object
from flexbench.objects.model import ArticulatedObject
from flexbench.objects.splits import DEFAULT_MANIFEST, load_split
from flexbench.render import SlotPictures

RENDER_MODES = ["rgb_array"]


def _spaces(config: EnvConfig) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
    act = spaces.Box(-config.max_force, config.max_force, (ACTION_DIM,), np.float32)
    return obs, act


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode not in (None, *RENDER_MODES):
        raise EnvConfigError(f"render_mode: expected one of {RENDER_MODES} or None, got {render_mode!r}")


def _reset_core(core: ForceSpaceEnv, slots: np.ndarray, seed: int | None,
                rng: np.random.Generator) -> np.random.Generator:
    """Start episodes in `slots`; a seed reseeds everything the core draws from (episodes and physics). Returns the
    generator the core now draws from, which the gymnasium env shares as its `np_random`."""
    if seed is not None:
        core.reset(seed)  # every slot, from the seed
        return core.rng
    core.rng = rng
    core.reset_slots(slots)
    return rng


class ForceSpaceGymEnv(gymnasium.Env):
    """One force-space episode at a time (ForceSpaceEnv with a single slot)."""

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 20}

    def __init__(self, objects: Sequence[ArticulatedObject], config: EnvConfig | None = None,
                 backend: str = "mujoco", render_mode: str | None = None) -> None:
        _check_render_mode(render_mode)
        config = dataclasses.replace(config or EnvConfig(), num_envs=1)
        self.core = ForceSpaceEnv(objects, config, backend)
        self.observation_space, self.action_space = _spaces(config)
        self.render_mode = render_mode
        self._pictures = SlotPictures(self.core)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._np_random = _reset_core(self.core, np.zeros(1, dtype=np.int64), seed, self.np_random)
        return self.core.obs[0].copy(), {}

    def step(self, action: np.ndarray):
        core = self.core
        obs, reward, terminated, truncated = core.step(np.asarray(action, dtype=np.float64).reshape(1, ACTION_DIM))
        success = bool(core.success[0])
        info = {"success": success, "is_success": success, "cos": float(core.cos[0]), "q": float(core.q[0])}
        if terminated[0] or truncated[0]:
            info["chi"] = float(core.log.chi[-1])
        return obs[0].copy(), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self) -> np.ndarray | None:
        """The scene as an (H, W, 3) uint8 picture in rgb_array mode (None without a render mode)."""
        return self._pictures.frame(0) if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._pictures.close()
        self.core.close()


class ForceSpaceVectorEnv(VectorEnv):
    """N force-space slots as a gymnasium VectorEnv, in any of gymnasium's autoreset modes (module docstring)."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": RENDER_MODES,
                                "render_fps": 20}

    def __init__(self, objects: Sequence[ArticulatedObject], config: EnvConfig | None = None,
                 backend: str = "mujoco", autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None) -> None:
        _check_render_mode(render_mode)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            choices = ", ".join(m.value for m in AutoresetMode)
            raise EnvConfigError(f"autoreset_mode: expected one of {choices}, got {autoreset_mode!r}") from None
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        config = config or EnvConfig()
        self.core = ForceSpaceEnv(objects, config, backend)
        self.num_envs = config.num_envs
        self.render_mode = render_mode
        self.single_observation_space, self.single_action_space = _spaces(config)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.num_envs, STATE_DIM), np.float32)
        self.action_space = spaces.Box(-config.max_force, config.max_force, (self.num_envs, ACTION_DIM), np.float32)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: slots to restart on the next step
        self._all = np.ones(self.num_envs, dtype=bool)
        self._pictures = SlotPictures(self.core)

    @property
    def autoreset_mode(self) -> AutoresetMode:
        return self.metadata["autoreset_mode"]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Restart every slot, or only those of options["reset_mask"] (a bool (N,) array) when no seed is given."""
        if seed is not None:
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seed)
        mask = (options or {}).get("reset_mask")
        slots = self._all if mask is None or seed is not None else np.asarray(mask)
        if slots.dtype != bool or slots.shape != (self.num_envs,):
            raise EnvConfigError(f"reset_mask: expected a bool array of shape ({self.num_envs},), got {slots!r}")
        self._np_random = _reset_core(self.core, slots, seed, self.np_random)
        self._autoreset[slots] = False
        return self.core.obs.copy(), {}

    def step(self, actions: np.ndarray):
        core = self.core
        obs, reward, terminated, truncated = core.step(actions)
        done = terminated | truncated
        infos: dict[str, Any] = {"success": core.success.copy(), "_success": self._all,
                                 "is_success": core.success.copy(), "_is_success": self._all}
        if done.any():
            chi = np.zeros(self.num_envs)
            chi[done] = core.log.chi[-int(done.sum()):]  # _finish logs the ended slots in slot order
            infos["chi"], infos["_chi"] = chi, done.copy()
        mode = self.autoreset_mode
        if mode == AutoresetMode.SAME_STEP and done.any():
            final = {k: v.copy() for k, v in infos.items() if not k.startswith("_")}
            infos["final_obs"], infos["_final_obs"] = obs.copy(), done.copy()  # rows valid where _final_obs
            infos["final_info"] = {**final, **{f"_{k}": done.copy() for k in final}}
            infos["_final_info"] = done.copy()
            core.reset_slots(done)
        elif mode == AutoresetMode.NEXT_STEP:
            if self._autoreset.any():  # these slots were finished: they took no force and now restart
                core.reset_slots(self._autoreset)
            self._autoreset = done.copy()
        return core.obs.copy(), reward.copy(), terminated.copy(), truncated.copy(), infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One (H, W, 3) uint8 picture per slot in rgb_array mode (None without a render mode)."""
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._pictures.frame(s) for s in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        self._pictures.close()
        self.core.close()


# ---- the registered id's factories --------------------------------------------------------------------------
def env_objects(joint: str, objects: Sequence[ArticulatedObject | str | os.PathLike] | None = None,
                split: str = "train", manifest: str | os.PathLike = DEFAULT_MANIFEST) -> list[ArticulatedObject]:
    """The env's objects: `objects` (loaded objects or object folders), else the split's objects of `joint`."""
    if objects is not None:
        return [o if isinstance(o, ArticulatedObject) else load_object(Path(o), joint_type=joint) for o in objects]
    entries = [e for e in load_split(manifest, split) if e.joint_type == joint]
    if not entries:
        raise EnvConfigError(f"split {split!r} of {manifest}: no {joint} objects")
    return [load_object(e.path, target_link=e.link, joint_type=e.joint_type, scale=e.scale) for e in entries]


def env_config(config_class: type = EnvConfig, **fields: Any) -> Any:
    """A `config_class` (EnvConfig, or another dataclass of settings) from keyword fields (None means the default);
    an unknown field is a one-line error."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise EnvConfigError(f"unknown env setting(s) {', '.join(unknown)}; expected {config_class.__name__} "
                             f"fields: {', '.join(sorted(known))}")
    return config_class(**{k: v for k, v in fields.items() if v is not None})


def make_env(backend: str = "mujoco", joint: str = "prismatic", objects=None, split: str = "train",
             manifest: str | os.PathLike = DEFAULT_MANIFEST, frame: str = "axis", reward: str = "paper",
             profile: str | None = None, render_mode: str | None = None, **config: Any) -> ForceSpaceGymEnv:
    """`gymnasium.make("flexbench/ForceSpace-v0", ...)`: one force-space env; other EnvConfig fields as keywords."""
    cfg = env_config(joint=joint, frame=frame, reward=reward, profile=profile, **config)
    return ForceSpaceGymEnv(env_objects(joint, objects, split, manifest), cfg, backend, render_mode)


def make_vector_env(num_envs: int = 1, backend: str = "mujoco", joint: str = "prismatic", objects=None,
                    split: str = "train", manifest: str | os.PathLike = DEFAULT_MANIFEST, frame: str = "axis",
                    reward: str = "paper", profile: str | None = None, render_mode: str | None = None,
                    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                    **config: Any) -> ForceSpaceVectorEnv:
    """`gymnasium.make_vec("flexbench/ForceSpace-v0", num_envs=N, ...)`: N slots in one backend scene."""
    cfg = env_config(joint=joint, frame=frame, reward=reward, profile=profile, num_envs=num_envs, **config)
    return ForceSpaceVectorEnv(env_objects(joint, objects, split, manifest), cfg, backend, autoreset_mode,
                               render_mode)
