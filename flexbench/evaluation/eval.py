"""Force-space evaluation: a policy opens held-out objects, no robot; success and the v2 metrics per object and seed.

For each joint type the policy handles, one scene holds `trials` instances of every object of that type (one slot
per trial, each slot fixed to its object). A seed draws every trial's yaw (uniform in the yaw range), force point
and, under the randomized profile, its physics; each episode runs until success (>= 80 % of the joint range) or
the step cap. The env runs in the world frame: a policy applies its own frame (flexbench.learn.policy). A scene
the simulator refuses is retried object by object, and an object it still refuses is a failed row with reason
`sim_error`, never a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Callable

import numpy as np

from flexbench.backends import BackendError
from flexbench.envs.force_space import EnvConfig, EpisodeRecorder, ForceSpaceEnv
from flexbench.evaluation.metrics import EpisodeMetrics, MetricsTracker
from flexbench.evaluation.results import SCHEMA_VERSION, ResultRow
from flexbench.learn.policy import Policy
from flexbench.objects.model import ArticulatedObject
from flexbench.profiles import load_profile


@dataclass
class EvalConfig:
    backend: str = "mujoco"
    trials: int = 20
    seeds: int = 10
    first_seed: int = 0
    yaw_range: float = math.pi  # yaw uniform in (-yaw_range, yaw_range)
    episode_steps: int = 200
    success_fraction: float = 0.8
    gravity: bool = False
    profile: str = "matched"  # physics profile name or id (flexbench.profiles)


@dataclass
class ObjectResult:
    """One object under one seed: `trials` episodes, their metrics, and why each failed ("" for a success)."""

    object_index: int
    seed: int
    metrics: EpisodeMetrics
    failures: list[str]

    @property
    def success_rate(self) -> float:
        return float(self.metrics.success.mean())

    @property
    def successes(self) -> np.ndarray:
        return self.metrics.success

    @property
    def lengths(self) -> np.ndarray:
        return self.metrics.length


@dataclass
class EvalRun:
    objects: list[ArticulatedObject]
    categories: list[str]  # per object: the split manifest's category (PartNet's model_cat may differ)
    step_cap: int = 200
    profile: str = "matched_v1"
    results: list[ObjectResult] = field(default_factory=list)
    sim_version: str = ""
    robot: str = "none"  # the arm that executed the policy (flexbench.execution); "none" in force space
    grasp_mode: str = "none"

    def table(self, by: str = "object") -> list[tuple[str, str, float, float, int, float, float]]:
        """(name, joint type, success mean, std over seeds, episodes, censored steps to open, chi) per object or
        per category."""
        groups: dict[tuple[str, str], dict[int, list[ObjectResult]]] = {}
        for r in self.results:
            o = self.objects[r.object_index]
            name = o.anno_id if by == "object" else self.categories[r.object_index]
            groups.setdefault((name, o.joint_type), {}).setdefault(r.seed, []).append(r)
        out = []
        for (name, joint), seeds in groups.items():
            per_seed = np.array([np.mean(np.concatenate([r.successes for r in v])) for v in seeds.values()])
            std = float(per_seed.std(ddof=1)) if len(per_seed) > 1 else float("nan")
            every = [r for v in seeds.values() for r in v]
            success = np.concatenate([r.successes for r in every])
            steps = np.where(success, np.concatenate([r.lengths for r in every]), self.step_cap)
            chi = np.concatenate([r.metrics.chi for r in every])
            out.append((name, joint, float(per_seed.mean()), std, len(success), float(steps.mean()), _mean(chi)))
        return out


def evaluate_policy(
    policy: Policy,
    objects: list[ArticulatedObject],
    config: EvalConfig,
    progress: Callable[[int], None] | None = None,
    categories: list[str] | None = None,
    recorder: EpisodeRecorder | None = None,
) -> EvalRun:
    """Run `config.seeds` x `config.trials` episodes on every object whose joint type the policy handles.
    Every scene is built on the registered backend `config.backend`; `progress(n)` is called after each seed of each scene with the number of episodes done; `categories` override the objects';
    `recorder` (e.g. an McapRecorder) receives every episode, numbered across scenes."""
    run = EvalRun(objects, categories if categories is not None else [o.category for o in objects],
                  config.episode_steps, load_profile(config.profile).id)
    episodes = 0
    for joint in ("prismatic", "revolute"):
        if policy.joint not in (None, joint):
            continue
        chosen = [i for i, o in enumerate(objects) if o.joint_type == joint]
        if chosen:
            episodes = _evaluate_scene(run, policy, chosen, config, progress, recorder, episodes)
    return run


def _evaluate_scene(run: EvalRun, policy: Policy, chosen: list[int], config: EvalConfig, progress: Callable[[int], None] | None,
                    recorder: EpisodeRecorder | None, episodes: int) -> int:
    """Every seed of one scene holding `chosen` objects (one joint type); returns the episodes numbered so far."""
    objects = run.objects
    joint = objects[chosen[0]].joint_type
    slot_objects = [[k] for k in range(len(chosen)) for _ in range(config.trials)]
    env_cfg = EnvConfig(joint=joint, num_envs=len(slot_objects), episode_steps=config.episode_steps,
                        max_force=policy.max_force, success_fraction=config.success_fraction, frame="world",
                        yaw_range=(-config.yaw_range, config.yaw_range), gravity=config.gravity,
                        profile=config.profile)
    try:
        env = ForceSpaceEnv([objects[i] for i in chosen], env_cfg, config.backend, slot_objects=slot_objects)
    except BackendError as exc:
        if len(chosen) > 1:  # find the object the simulator refuses; the others are evaluated as usual
            for i in chosen:
                episodes = _evaluate_scene(run, policy, [i], config, progress, recorder, episodes)
            return episodes
        _record_refused(run, chosen[0], config, f"sim_error: {exc}", progress)
        return episodes
    env.recorder, env.episodes_started = recorder, episodes
    slot_object = np.repeat(np.arange(len(chosen)), config.trials)
    reseed = getattr(policy, "reseed", None)  # a stochastic baseline draws the same forces for the same seed
    try:
        run.sim_version = env.backend.simulator_version()
        for s in range(config.seeds):
            seed = config.first_seed + s
            if reseed is not None:
                reseed(seed)
            env.reset(seed=seed)
            tracker = MetricsTracker(env)
            while env.running.any():
                env.step(policy.act(env.world_state))
                tracker.after_step()
            metrics = tracker.result()
            for k, i in enumerate(chosen):
                m = metrics.select(slot_object == k)
                run.results.append(ObjectResult(i, seed, m, ["" if ok else "timeout" for ok in m.success]))
            if progress is not None:
                progress(len(slot_objects))
    finally:
        episodes = env.episodes_started
        env.close()
    return episodes


def _record_refused(run: EvalRun, index: int, config: EvalConfig, reason: str,
                    progress: Callable[[int], None] | None) -> None:
    """Every episode of an object the simulator refused, as failures with `reason` (metrics empty)."""
    n = config.trials
    nan = np.full(n, np.nan)
    metrics = EpisodeMetrics(np.zeros(n, dtype=bool), np.full(n, config.episode_steps), nan, nan, nan, nan, nan, nan)
    for s in range(config.seeds):
        run.results.append(ObjectResult(index, config.first_seed + s, metrics, [reason] * n))
        if progress is not None:
            progress(n)


def _mean(values: np.ndarray) -> float:
    """Mean of the finite values; NaN (empty in the CSV) when there are none."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if len(finite) else float("nan")


def result_rows(run: EvalRun, card: dict | None, method: str, eval_backend: str, split: str,
                hardware: str, flexbench_version: str, git_commit: str) -> list[ResultRow]:
    """results_raw.csv rows of an evaluation; `card` is the policy's run card (None for a built-in baseline).
    train_env_steps, wall_time_s and num_envs describe the training run; sim_version the eval simulator."""
    date = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    profile = load_profile(run.profile)
    card = card or {}
    train_profile = load_profile(card.get("env", {}).get("profile", "matched")).name if card else "none"
    rows = []
    for r in run.results:
        o, m = run.objects[r.object_index], r.metrics
        reasons = [f.partition(":")[0] for f in r.failures]
        successes = int(m.success.sum())
        rows.append(ResultRow(
            schema_version=SCHEMA_VERSION, run_id=card.get("run_id", method), date_utc=date, method=method,
            algo=card.get("algo", "none"), profile=profile.name, profile_version=profile.version,
            train_profile=train_profile, train_backend=card.get("backend", "none"), eval_backend=eval_backend,
            robot=run.robot, grasp_mode=run.grasp_mode, object_id=o.anno_id, object_category=run.categories[r.object_index],
            joint_type=o.joint_type, split=split, seed=r.seed, n_episodes=len(m.success), n_success=successes,
            success_rate=r.success_rate, fail_timeout=reasons.count("timeout"),
            fail_no_reachable_grasp=reasons.count("no_reachable_grasp"), fail_grasp_lost=reasons.count("grasp_lost"),
            fail_wrong_joint_type=reasons.count("wrong_joint_type"), fail_sim_error=reasons.count("sim_error"), step_cap=run.step_cap, return_mean=_mean(m.ret),
            ep_len_mean=_mean(m.length.astype(float)), chi_mean=_mean(m.chi),
            steps_to_open_censored_mean=float(np.where(m.success, m.length, run.step_cap).mean()),
            steps_to_open_success_mean=_mean(m.length[m.success].astype(float)),
            peak_force_mean=_mean(m.peak_force), force_mean=_mean(m.mean_force), work_mean=_mean(m.work),
            open_fraction_mean=_mean(m.open_fraction),
            train_env_steps=int(card.get("env_steps", 0)), wall_time_s=float(card.get("wall_time_s", 0.0)),
            num_envs=int(card.get("num_envs", 0)), hardware=hardware, flexbench_version=flexbench_version,
            git_commit=git_commit, sim_version=run.sim_version, config_hash=card.get("config_hash", ""),
        ))
    return rows
