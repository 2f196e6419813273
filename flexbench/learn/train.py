"""One training run, start to finish: objects -> env -> learner -> loop with curriculum, convergence, checkpoints.

The loop stops when the run has converged (chi >= 0.75 over the last 100 episodes, at the last curriculum stage),
at `max_steps` env steps or at `max_time_s` seconds of wall time (counted from the start, env construction
included, summed over resumed sessions). Checkpoints are written every `checkpoint_every_s` seconds and/or
`checkpoint_every_steps` env steps, on Ctrl-C, and at the end; a resumed run continues from the last one with fresh
episodes (the simulator's mid-episode state is not saved) and the learner, RNGs, curriculum and episode log restored.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import torch

from flexbench.learn import interrupt
from flexbench.envs.force_space import ACTION_DIM, STATE_DIM, EnvConfig, ForceSpaceEnv
from flexbench.learn.curriculum import (FULL_YAW, RANDOMIZED_PRISMATIC_STAGES, RANDOMIZED_PRISMATIC_STRENGTHS,
                                        RANDOMIZED_REVOLUTE_STRENGTHS, REVOLUTE_STAGES, Curriculum, CurriculumConfig)
from flexbench.profiles import load_profile
from flexbench.learn.ppo import PPOConfig, PPOLearner
from flexbench.learn.td3 import TD3, TD3Config
from flexbench.objects.model import ArticulatedObject, FlexJointType
from flexbench.runs import (
    CARD_FILE,
    CARD_FORMAT,
    CHECKPOINT_FILE,
    CONVERGED,
    CURVE_CSV,
    CURVE_PNG,
    INTERRUPTED,
    MAX_STEPS,
    MAX_TIME,
    RUNNING,
    LearningCurve,
    RunError,
    atomic_torch_save,
    hardware,
    load_checkpoint,
    read_card,
    save_policy,
    versions,
    write_card,
)


@dataclass
class TrainConfig:
    """Everything that defines a training run; stored resolved in the run card."""

    backend: str = "mujoco"
    algo: Literal["td3", "ppo"] = "td3"
    objects: str = "train"  # a split of the default manifest, MANIFEST:SPLIT, a manifest, or object folder(s)
    seed: int = 0
    max_steps: int = 2_000_000  # env steps (transitions), summed over slots
    max_time_s: float = 0.0  # 0: no limit
    stop_on_convergence: bool = True
    checkpoint_every_s: float = 30.0
    checkpoint_every_steps: int = 0  # 0: by time only
    log_every_s: float = 0.5
    threads: int = 1  # torch threads: the simulator runs in the same process, between learner calls
    env: EnvConfig = field(default_factory=EnvConfig)
    td3: TD3Config = field(default_factory=TD3Config)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    curriculum: CurriculumConfig | None = None  # None: the joint's default (revolute yaw stages; prismatic: full
    # yaw; under a randomized profile both ramp the randomization strength over their stages)

    def resolved(self) -> TrainConfig:
        """A copy with the curriculum filled in from the joint type."""
        cfg = dataclasses.replace(self)
        randomized = load_profile(cfg.env.profile).randomized
        if cfg.curriculum is None and cfg.env.joint == "prismatic" and randomized:
            cfg.curriculum = CurriculumConfig(stages=RANDOMIZED_PRISMATIC_STAGES, strengths=RANDOMIZED_PRISMATIC_STRENGTHS)
        elif cfg.curriculum is None and randomized:
            cfg.curriculum = CurriculumConfig(stages=REVOLUTE_STAGES, strengths=RANDOMIZED_REVOLUTE_STRENGTHS)
        elif cfg.curriculum is None:
            stages = REVOLUTE_STAGES if cfg.env.joint == "revolute" else FULL_YAW
            cfg.curriculum = CurriculumConfig(stages=stages)
        cfg.env = dataclasses.replace(cfg.env, yaw_range=tuple(cfg.curriculum.stages[0]))
        return cfg

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "config") -> TrainConfig:
        """Rebuild a config from its to_dict/JSON/YAML form (any subset of fields); RunError names a field that
        is unknown or of the wrong type."""
        return _dataclass_from_dict(cls, data, where)


def _dataclass_from_dict(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise RunError(f"{where}: expected a mapping of {cls.__name__} fields, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(str(k) for k in data if k not in names)
    if unknown:
        raise RunError(f"{where}: unknown {cls.__name__} field(s) {', '.join(unknown)}")
    defaults, kwargs = cls(), {}
    for name, value in data.items():
        default, here = getattr(defaults, name), f"{where}.{name}"
        if name == "curriculum":
            default = CurriculumConfig()
        if dataclasses.is_dataclass(default):
            kwargs[name] = None if value is None and name == "curriculum" else _dataclass_from_dict(
                type(default), value, here)
        else:
            kwargs[name] = _typed(value, default, here)
    return cls(**kwargs)


def _typed(value: Any, default: Any, where: str) -> Any:
    """`value` (lists back to tuples) if it has the default's type (an int is a float; None allowed where the
    default is None), else RunError."""
    if isinstance(value, list):
        value = _tuples(value)
    kind = type(default)
    if default is None:
        return value
    ok = (isinstance(value, bool) if kind is bool else
          isinstance(value, (int, float)) and not isinstance(value, bool) if kind is float else
          isinstance(value, int) and not isinstance(value, bool) if kind is int else isinstance(value, kind))
    if not ok:
        raise RunError(f"{where}: expected {kind.__name__}, got {ascii(value)[:60]}")
    return float(value) if kind is float else value


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def resolve_objects(spec: str, joint: FlexJointType) -> list[ArticulatedObject]:
    """The training objects of `joint` type named by `spec` (see TrainConfig.objects)."""
    from flexbench.objects.loader import load_object
    from flexbench.objects.splits import DEFAULT_MANIFEST, load_split_objects

    path = Path(spec)
    if path.is_dir() and (path / "mobility.urdf").is_file():
        objects = [load_object(path, joint_type=joint)]
    elif path.is_dir():
        folders = sorted(p for p in path.iterdir() if (p / "mobility.urdf").is_file())
        if not folders:
            raise RunError(f"{path}: no object folders (with mobility.urdf) inside")
        objects = [load_object(p) for p in folders]
    elif path.is_file():
        objects = load_split_objects(path, "train")
    elif ":" in spec:
        manifest, _, split = spec.rpartition(":")
        objects = load_split_objects(manifest, split)
    else:
        objects = load_split_objects(DEFAULT_MANIFEST, spec)
    chosen = [o for o in objects if o.joint_type == joint]
    if not chosen:
        raise RunError(f"objects {spec!r}: none has a {joint} target joint ({len(objects)} object(s) found)")
    return chosen


@dataclass
class TrainResult:
    run_dir: Path
    status: str
    converged: bool
    env_steps: int
    wall_time_s: float
    chi: float
    success: float
    stage: int


class Trainer:
    """Owns the env, the learner, the curriculum and the run folder of one run (see the module docstring)."""

    def __init__(self, config: TrainConfig, out: Path, resume: bool = False,
                 progress: Callable[[dict[str, float]], None] | None = None) -> None:
        self.t0 = time.perf_counter()
        self.out = Path(out)
        checkpoint = None
        if resume:
            card = read_card(self.out)
            stored = TrainConfig.from_dict(card["config"], f"{self.out / CARD_FILE}: config")
            stored.max_steps, stored.max_time_s = config.max_steps, config.max_time_s
            config = stored
            checkpoint = load_checkpoint(self.out)
        elif (self.out / CARD_FILE).exists():
            raise RunError(f"{self.out}: already holds a run; pass --resume to continue it or choose a new --out")
        self.config = cfg = config.resolved()
        torch.set_num_threads(max(1, cfg.threads))
        self.objects = resolve_objects(cfg.objects, cfg.env.joint)
        self.env = ForceSpaceEnv(self.objects, cfg.env, cfg.backend, seed=cfg.seed)
        self.curriculum = Curriculum(cfg.curriculum)
        if cfg.algo == "td3":
            self.learner: TD3 | PPOLearner = TD3(cfg.td3, cfg.env.max_force, seed=cfg.seed)
        elif cfg.algo == "ppo":
            self.learner = PPOLearner(cfg.ppo, self.env, seed=cfg.seed, on_done=self.on_episodes)
        else:
            raise RunError(f"algo: expected 'td3' or 'ppo', got {cfg.algo!r}")
        self.curve = LearningCurve()
        self.wall_offset = 0.0
        self.resumed_at: list[int] = []
        self.converged_at_s: float | None = None
        if checkpoint is not None:
            self._restore(checkpoint)
        self._apply_stage()
        self.progress = progress
        self.status = RUNNING
        self._last_log = self._last_ckpt = time.perf_counter()
        self._last_ckpt_steps = self.env.env_steps
        self._rate = (time.perf_counter(), self.env.env_steps)
        self.out.mkdir(parents=True, exist_ok=True)
        if checkpoint is None:
            self.write_card()

    def _restore(self, checkpoint: dict[str, Any]) -> None:
        """Continue from a checkpoint; one that does not fit this run's config is a RunError, not a traceback."""
        try:
            self.learner.load_state_dict(checkpoint["learner"])
            self.env.load_state_dict(checkpoint["env"])
            self.curriculum.load_state_dict(checkpoint["curriculum"])
            self.curve.rows = [dict(r) for r in checkpoint["curve"]]
            self.wall_offset = float(checkpoint["wall_time_s"])
            self.resumed_at = [int(x) for x in checkpoint["resumed_at"]] + [self.env.env_steps]
            self.converged_at_s = checkpoint["converged_at_s"]
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError, AttributeError) as exc:
            self.env.close()
            raise RunError(f"{self.out / CHECKPOINT_FILE}: does not fit the run card's config "
                           f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None

    # ---- the loop -------------------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train until a stop condition; on Ctrl-C the state is saved before the interrupt propagates."""
        try:
            if self.config.algo == "td3":
                self._td3_loop()
            else:
                self._ppo_loop()
        except KeyboardInterrupt:
            self.finish(INTERRUPTED)
            raise
        return self.finish(self.status)

    def _td3_loop(self) -> None:
        env, agent = self.env, self.learner
        assert isinstance(agent, TD3)
        obs = env.reset()
        prev = np.empty_like(obs)
        c = agent.config
        while not self.should_stop():
            stuck = (env.t >= c.stuck_steps) & (env.q - env.lower < c.stuck_fraction * (env.upper - env.lower))
            action = agent.explore(obs, stuck)
            prev[:] = obs
            obs, reward, terminated, truncated = env.step(action)
            agent.observe(prev, env.action, reward, obs, terminated)
            done = terminated | truncated
            if done.any():
                env.reset_slots(done)
                self.on_episodes()
            self.tick()

    def _ppo_loop(self) -> None:
        assert isinstance(self.learner, PPOLearner)
        while not self.should_stop():
            self.learner.iterate()
            self.tick()

    def on_episodes(self) -> None:
        """Episodes just ended: let the curriculum read the log."""
        if self.curriculum.update(self.env.log, self.env.env_steps):
            self._apply_stage()
        if self.curriculum.converged and self.converged_at_s is None:
            self.converged_at_s = self.wall_time()

    def _apply_stage(self) -> None:
        self.env.yaw_range = self.curriculum.yaw_range
        self.env.physics.strength = self.curriculum.strength
        self.env.stage = self.curriculum.stage
        if isinstance(self.learner, TD3):
            self.learner.stage = self.curriculum.stage

    def wall_time(self) -> float:
        return self.wall_offset + time.perf_counter() - self.t0

    def should_stop(self) -> bool:
        if interrupt.requested.is_set():  # a Ctrl-C whose KeyboardInterrupt a destructor swallowed
            raise KeyboardInterrupt
        cfg = self.config
        if self.curriculum.converged and cfg.stop_on_convergence:
            self.status = CONVERGED
        elif self.env.env_steps >= cfg.max_steps:
            self.status = MAX_STEPS
        elif cfg.max_time_s > 0 and self.wall_time() >= cfg.max_time_s:
            self.status = MAX_TIME
        else:
            return False
        return True

    def tick(self) -> None:
        """Per-iteration bookkeeping: curve rows and progress every log_every_s, checkpoints on schedule."""
        now = time.perf_counter()
        cfg = self.config
        if now - self._last_log >= cfg.log_every_s:
            self._last_log = now
            row = self.stats()
            self.curve.append(row)
            if self.progress is not None:
                self.progress(row)
        steps_due = cfg.checkpoint_every_steps > 0 and self.env.env_steps - self._last_ckpt_steps >= cfg.checkpoint_every_steps
        time_due = cfg.checkpoint_every_s > 0 and now - self._last_ckpt >= cfg.checkpoint_every_s
        if steps_due or time_due:
            self.checkpoint()

    def stats(self) -> dict[str, float]:
        """The current learning-curve row (windows over the last 100 finished episodes)."""
        log, now = self.env.log, time.perf_counter()
        t_prev, s_prev = self._rate
        rate = (self.env.env_steps - s_prev) / max(now - t_prev, 1e-9)
        self._rate = (now, self.env.env_steps)
        w = self.config.curriculum.window
        mean = (lambda x: float(x[-w:].mean()) if len(x) else float("nan"))
        lo, hi = self.curriculum.yaw_range
        return {"wall_s": self.wall_time(), "env_steps": self.env.env_steps, "episodes": log.count,
                "updates": self.learner.updates, "chi": mean(log.chi), "success": mean(log.success),
                "return": mean(log.ret), "ep_len": mean(log.length), "stage": self.curriculum.stage,
                "yaw_lo": lo, "yaw_hi": hi, "steps_per_s": rate}

    # ---- saving ---------------------------------------------------------------------------------------------
    def checkpoint(self) -> None:
        """Add a curve row, then write policy.pt, checkpoint.pt, the curve CSV and the run card (each atomically)."""
        self.curve.append(self.stats())
        save_policy(self.out, self.learner.deployable_network())
        atomic_torch_save({
            "format": CARD_FORMAT,
            "learner": self.learner.state_dict(),
            "env": self.env.state_dict(),
            "curriculum": self.curriculum.state_dict(),
            "curve": self.curve.rows,
            "wall_time_s": self.wall_time(),
            "resumed_at": self.resumed_at,
            "converged_at_s": self.converged_at_s,
        }, self.out / CHECKPOINT_FILE)
        self.curve.write_csv(self.out / CURVE_CSV)
        self.write_card()
        self._last_ckpt, self._last_ckpt_steps = time.perf_counter(), self.env.env_steps

    def finish(self, status: str) -> TrainResult:
        self.status = status
        self.checkpoint()
        cfg = self.config
        title = f"{cfg.algo} {cfg.env.joint} on {cfg.backend} ({cfg.env.frame} frame, seed {cfg.seed})"
        self.curve.write_png(self.out / CURVE_PNG, title)
        self.env.close()
        last = self.curve.rows[-1]
        return TrainResult(self.out, status, self.curriculum.converged, self.env.env_steps, self.wall_time(),
                           last["chi"], last["success"], self.curriculum.stage)

    def write_card(self) -> None:
        cfg, env = self.config, self.env
        config = cfg.to_dict()
        log = env.log
        w = cfg.curriculum.window
        write_card(self.out, {
            "format": CARD_FORMAT,
            "run_id": self.out.resolve().name,
            "status": self.status,
            "converged": self.curriculum.converged,
            "algo": cfg.algo,
            "backend": cfg.backend,
            "sim_version": env.backend.simulator_version(),
            "seed": cfg.seed,
            "num_envs": cfg.env.num_envs,
            "env": {"joint": cfg.env.joint, "frame": cfg.env.frame, "max_force": cfg.env.max_force,
                    "reward": cfg.env.reward, "profile": cfg.env.profile, "state_dim": STATE_DIM,
                    "action_dim": ACTION_DIM},
            "network": self.learner.network_card(),
            "objects": [{"id": o.anno_id, "name": o.name, "category": o.category, "folder": str(o.folder)}
                        for o in self.objects],
            "wall_time_s": round(self.wall_time(), 3),
            "converged_at_s": self.converged_at_s,
            "resumed_at_env_steps": self.resumed_at,
            "env_steps": env.env_steps,
            "updates": self.learner.updates,
            "episodes": log.count,
            "chi_last_100": float(log.chi[-w:].mean()) if log.count else None,
            "success_last_100": float(log.success[-w:].mean()) if log.count else None,
            "curriculum": {"stage": self.curriculum.stage, "stages": len(cfg.curriculum.stages),
                           "advances": self.curriculum.history},
            "config": config,
            "config_hash": config_hash(config),
            "versions": versions(),
            "hardware": hardware(),
            "date_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        })


def config_hash(config: dict[str, Any]) -> str:
    """A short hash of what makes runs comparable: the config without run-control settings."""
    keep = {k: v for k, v in config.items() if k not in ("max_steps", "max_time_s", "checkpoint_every_s",
                                                         "checkpoint_every_steps", "log_every_s", "threads")}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:12]

