"""Cross-backend robot checks: kinematic and dynamic agreement with MuJoCo, and OSC tracking of random targets.

Used by `flexbench robots check`, the robot tests and benchmarks/osc.py. Each backend builds its robot-only scene
(`Backend.robot_scene`, a "module:Class" class attribute like `renderer`) through the backend registry, so the
core never imports a simulator.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import numpy as np

from flexbench.backends import SimConfig, load_backend
from flexbench.backends.errors import BackendError
from flexbench.backends.robot_view import RobotScene
from flexbench.control import OSC, OSCConfig, rotation_angle
from flexbench.robots.description import RobotDescription, robot

REFERENCE_BACKEND = "mujoco"
FK_TOLERANCE_M = 1e-5
FK_TOLERANCE_DEG = 0.01
DYNAMICS_TOLERANCE = 0.01  # relative Frobenius (mass matrix) / Euclidean (bias) norm
TRACK_TOLERANCE_M = 0.005
TRACK_TOLERANCE_DEG = 2.0
TRACK_TIME_S = 2.0


def make_robot_scene(backend: str, robot_name: str, poses: np.ndarray, config: SimConfig | None = None) -> RobotScene:
    """A robot-only scene of `robot_name` arms at base `poses` (N, 4) on the registered `backend`."""
    desc = robot(robot_name)
    cls = load_backend(backend)
    path = getattr(cls, "robot_scene", None)
    if not path:
        raise BackendError(f"backend {backend!r} declares no robot scene (class attribute robot_scene)")
    module, name = path.split(":")
    scene_class = getattr(importlib.import_module(module), name)
    return scene_class(desc, np.asarray(poses, dtype=np.float64), config or SimConfig(gravity=True))


def random_configurations(desc: RobotDescription, n: int, rng: np.random.Generator) -> np.ndarray:
    """n arm configurations uniform within the joint limits (an unlimited joint within +-pi)."""
    lower = np.where(np.isfinite(desc.lower), desc.lower, -math.pi)
    upper = np.where(np.isfinite(desc.upper), desc.upper, math.pi)
    return rng.uniform(lower, upper, size=(n, desc.dof))


@dataclass(frozen=True)
class Agreement:
    """Worst disagreement of one backend with the reference over random configurations."""

    robot: str
    backend: str
    configurations: int
    fk_position_m: float
    fk_angle_deg: float
    mass_relative: float
    bias_relative: float

    @property
    def ok(self) -> bool:
        return (self.fk_position_m <= FK_TOLERANCE_M and self.fk_angle_deg <= FK_TOLERANCE_DEG
                and self.mass_relative <= DYNAMICS_TOLERANCE and self.bias_relative <= DYNAMICS_TOLERANCE)


def _reads(scene: RobotScene, q: np.ndarray, qd: np.ndarray, gripper_q: np.ndarray) -> list[np.ndarray]:
    v = scene.robots
    v.set_joint_state(np.arange(v.num_arms), q, qd, gripper_q)
    return [v.ee_poses().copy(), v.mass_matrices().copy(), v.bias_forces().copy()]


def agreement(robot_name: str, backends: list[str], configurations: int = 1000, seed: int = 0,
              batch: int = 8) -> list[Agreement]:
    """FK, mass matrix and bias of each backend against MuJoCo at the same random q, qd (gripper half closed),
    `batch` arms per scene; every backend's scene has gravity on."""
    desc = robot(robot_name)
    rng = np.random.default_rng(seed)
    q = random_configurations(desc, configurations, rng)
    qd = rng.uniform(-1.0, 1.0, size=q.shape)
    grip = np.tile(desc.gripper.positions(0.5), (batch, 1))
    poses = np.zeros((batch, 4))
    poses[:, 0] = np.arange(batch)  # one metre apart
    names = [REFERENCE_BACKEND] + [b for b in backends if b != REFERENCE_BACKEND]
    scenes = [make_robot_scene(b, robot_name, poses) for b in names]
    worst = {b: np.zeros(4) for b in names[1:]}
    try:
        for start in range(0, configurations, batch):
            rows = slice(start, min(start + batch, configurations))
            k = rows.stop - rows.start
            qb, qdb = np.zeros((batch, desc.dof)), np.zeros((batch, desc.dof))
            qb[:k], qdb[:k] = q[rows], qd[rows]
            qb[k:] = desc.home
            ref_pose, ref_mass, ref_bias = _reads(scenes[0], qb, qdb, grip)
            for name, scene in zip(names[1:], scenes[1:]):
                pose, mass, bias = _reads(scene, qb, qdb, grip)
                errors = np.array([
                    np.linalg.norm(pose[:k, :3] - ref_pose[:k, :3], axis=1).max(),
                    np.degrees(rotation_angle(pose[:k, 3:], ref_pose[:k, 3:])).max(),
                    (np.linalg.norm(mass[:k] - ref_mass[:k], axis=(1, 2)) / np.linalg.norm(ref_mass[:k], axis=(1, 2))).max(),
                    (np.linalg.norm(bias[:k] - ref_bias[:k], axis=1)
                     / np.maximum(np.linalg.norm(ref_bias[:k], axis=1), 1e-12)).max(),
                ])
                worst[name] = np.maximum(worst[name], errors)
    finally:
        for scene in scenes:
            scene.close()
    return [Agreement(robot_name, b, configurations, *map(float, worst[b])) for b in names[1:]]


@dataclass(frozen=True)
class Tracking:
    """OSC tracking of random reachable pose targets on one backend (one arm per target, in one scene)."""

    robot: str
    backend: str
    targets: int
    distance_m: np.ndarray  # (T,) target distance from the start TCP
    final_position_m: np.ndarray  # (T,) error after `duration`
    final_angle_deg: np.ndarray
    settle_s: np.ndarray  # (T,) first time from which the error stays within tolerance; nan if never
    unstable: tuple[int, ...]  # arms whose state blew up (velocities beyond the bound)
    max_torque_ratio: float  # largest |tau| / limit seen (1 = saturated)

    @property
    def reached(self) -> np.ndarray:
        return np.isfinite(self.settle_s)

    @property
    def ok(self) -> bool:
        return bool(self.reached.all()) and not self.unstable


def reachable_targets(scene: RobotScene, n: int, rng: np.random.Generator, lo: float = 0.10, hi: float = 0.30,
                      spread: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """n TCP poses (positions (n, 3), quaternions (n, 4)) `lo`-`hi` m from the home TCP, each the forward
    kinematics of a configuration near home inside the joint limits (so reachable by construction)."""
    v = scene.robots
    desc = v.description
    home = np.tile(desc.home, (v.num_arms, 1))
    v.set_joint_state(np.arange(v.num_arms), home)
    start = v.ee_poses()[:, :3].copy()
    position, quat = np.zeros((n, 3)), np.zeros((n, 4))
    found = np.zeros(n, dtype=bool)
    lower = np.where(np.isfinite(desc.lower), desc.lower, -np.inf)
    upper = np.where(np.isfinite(desc.upper), desc.upper, np.inf)
    for _ in range(200):
        q = np.clip(home + rng.uniform(-spread, spread, size=home.shape), lower + 0.05, upper - 0.05)
        v.set_joint_state(np.arange(v.num_arms), q)
        d = np.linalg.norm(v.ee_poses()[:, :3] - start, axis=1)
        take = ~found & (d >= lo) & (d <= hi)
        position[take], quat[take] = v.ee_poses()[take, :3], v.ee_poses()[take, 3:]
        found |= take
        if found.all():
            break
    v.set_joint_state(np.arange(v.num_arms), home)
    if not found.all():
        raise BackendError(f"{desc.name}: found only {int(found.sum())} of {n} reachable targets {lo}-{hi} m away")
    return position, quat


def tracking(robot_name: str, backend: str, targets: int = 20, seed: int = 0, duration: float = TRACK_TIME_S,
             config: OSCConfig | None = None) -> Tracking:
    """Drive `targets` arms (one scene) from home to random reachable targets with the OSC for `duration` s."""
    rng = np.random.default_rng(seed)
    poses = np.zeros((targets, 4))
    poses[:, 0] = np.arange(targets)
    scene = make_robot_scene(backend, robot_name, poses)
    try:
        v = scene.robots
        position, quat = reachable_targets(scene, targets, rng)
        start = v.ee_poses()[:, :3].copy()
        osc = OSC(v, config)
        osc.set_targets(position, quat)
        limit = v.description.torque_limits
        peak = np.zeros(1)

        def on_substep(_k: int) -> None:
            tau = osc.torques()
            peak[0] = max(peak[0], float((np.abs(tau) / limit).max()))
            v.set_arm_torques(tau)

        steps = int(round(duration / scene.config.control_dt))
        pos_err, ang_err = np.zeros((steps, targets)), np.zeros((steps, targets))
        unstable: set[int] = set()
        for t in range(steps):
            scene.step(on_substep)
            unstable.update(v.unstable().tolist())
            pos_err[t] = np.linalg.norm(v.ee_poses()[:, :3] - position, axis=1)
            ang_err[t] = np.degrees(rotation_angle(v.ee_poses()[:, 3:], quat))
        within = (pos_err <= TRACK_TOLERANCE_M) & (ang_err <= TRACK_TOLERANCE_DEG)
        # settle: the first step from which every later step is within tolerance
        stays = np.flip(np.cumprod(np.flip(within, axis=0), axis=0), axis=0).astype(bool)
        first = np.where(stays.any(axis=0), stays.argmax(axis=0), -1)
        settle = np.where(first >= 0, (first + 1) * scene.config.control_dt, np.nan)
        return Tracking(robot_name, backend, targets, np.linalg.norm(position - start, axis=1), pos_err[-1],
                        ang_err[-1], settle, tuple(sorted(unstable)), peak[0])
    finally:
        scene.close()


@dataclass(frozen=True)
class GripperClosing:
    """The gripper closing from open (no object) with the arm held by gravity compensation, on one backend."""

    robot: str
    backend: str
    time_to_95_s: float  # until every driven joint has covered 95 % of its stroke; nan if never
    final_error: float  # worst |q - commanded| of the driven joints after `duration` (m or rad)
    coupling_error: float  # worst |q_joint - multiplier q_driven| of the linkage over the run (rad)


def gripper_closing(robot_name: str, backend: str, duration: float = 1.0) -> GripperClosing:
    """Close the gripper of one arm for `duration` s and measure its stroke time, final error and linkage error."""
    desc = robot(robot_name)
    scene = make_robot_scene(backend, robot_name, np.zeros((1, 4)))
    try:
        v, g = scene.robots, desc.gripper
        names = g.joint_names
        driven = [names.index(j) for j in g.driven]
        stroke = np.array(g.closed_q) - np.array(g.open_q)
        v.set_gripper(np.ones(1))

        state = {"substeps": 0, "reached": math.nan, "coupling": 0.0}

        def hold(_k: int) -> None:  # the reads are current before every substep: time the stroke per substep
            q = v.gripper_positions()[0]
            if math.isnan(state["reached"]) and ((q[driven] - np.array(g.open_q)) / stroke >= 0.95).all():
                state["reached"] = state["substeps"] * scene.config.timestep
            state["coupling"] = max(state["coupling"], float(g.coupling_error(q)))
            state["substeps"] += 1
            v.set_arm_torques(v.bias_forces())

        for _ in range(int(round(duration / scene.config.control_dt))):
            scene.step(hold)
        reached, coupling = state["reached"], state["coupling"]
        final = float(np.abs(v.gripper_positions()[0, driven] - np.array(g.closed_q)).max())
        return GripperClosing(robot_name, backend, reached, final, coupling)
    finally:
        scene.close()
