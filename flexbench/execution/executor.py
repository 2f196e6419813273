"""The robot executor: a force policy trained without a robot opens an object through an arm, on any backend.

One scene per object holds `trials` instances, each an arm at the origin of its own cell (facing +x) and the
object in front of it; every phase below runs batched over the instances, one OSC for all arms.

Placement: the object's base is `distance` m in front of the arm's base (revolute 0.7 m, prismatic 0.9 m, as in
the FLEX paper), its handle HANDLE_HEIGHT m above it; yaw 0 means the handle faces the robot, and each trial's yaw
is drawn uniformly from the joint type's range (revolute [-pi/2, 0], prismatic [-3pi/4, pi/4]). Objects start
closed (lower limit); `start_open=0.4` reproduces the authors' code (reported separately: the rows' grasp mode
reads `grasp+open0.4`). `yaw_range` narrows the yaw draw (a study of one orientation band).

Phases (control steps at 20 Hz, 25 OSC substeps each):
1. grasp: proposals from the handle (flexbench.execution.grasp), the first whose pre-grasp (PRE_GRASP m back
   along the approach) and grasp poses both pass IK; none: `no_reachable_grasp: no grasp proposal passed IK`. Among
   those, the first whose grasp, carried by the link, stays within IK to `success_fraction` open clear of the joint limits
   (flexbench.execution.path) is taken instead where one exists, with its pre-grasp on that path's elbow branch.
   The arm is set at the pre-grasp configuration (no transit planning), approaches in a straight line
   (`approach_steps`), closes the gripper (`close_steps`); the grasp holds when the driven joints stopped short of fully closed (something is
   between the pads; their opposite forces cancel in the net finger force, so that is no test); else `grasp_lost`.
   `grasp="attach"` (a study mode that separates control from grasping) welds the TCP to the target link where
   the approach ended (RobotView.attach) instead, the gripper left open, for the rest of the trial: no closing
   test; the drift test below stays, as a broken-weld test. Its rows read `attach` (`attach+open0.4`).
2. probe: the TCP moved forward, backward, left and right in the handle frame (flexbench.estimation's four
   directions, `probe_steps` steps each, the OSC target PROBE_OFFSET m ahead of the TCP), its
   trajectory fitted by `estimate_joint`; a wrong or unfittable type is `wrong_joint_type`.
3. policy: the state from the TCP position and the estimate (prismatic [h, p - p0], revolute [h, radial vector
   from the estimated axis]), each force F turned into the OSC target eef + FORCE_TO_OFFSET * F (the authors' code
   uses 0.1 with robosuite's delta scaling; here 0.005 m/N, so the 5 N cap commands 2.5 cm, which the OSC's kp 150
   turns into ~10 N at the handle against a stalled part, within what the pads' friction holds), the hand's
   orientation turned by the angle the TCP has swept about the estimated hinge (held for a slide), its roll about the
   held bar left free for FREE_ROLL_GRIPPERS (`free_about_bar`), the OSC's null-space posture the grasp path's
   configuration nearest the TCP (`follow_path`; home without a path); until
   >= `success_fraction` of the range (success) or `episode_steps` (`timeout`). The TCP drifting
   GRASP_LOST_DISTANCE m from its grasp point on the link (across the handle's length), or the gripper closing on
   nothing, is `grasp_lost`; an arm beyond the velocity bound is `sim_error: unstable`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Literal

import numpy as np

from flexbench.backends import BackendError, make_scene
from flexbench.backends.base import Backend, SimConfig
from flexbench.backends.scene import ObjectPlacement, RobotPlacement, SceneSpec
from flexbench.control import OSC
from flexbench.estimation import EstimationError, FitConfig, estimate_joint, set_open_fraction, world_directions
from flexbench.estimation.probe import ProbeConfig
from flexbench.evaluation.metrics import EpisodeMetrics
from flexbench.execution.grasp import (GRIPPER_STROKE, GRIPPER_TIP, GraspCandidate, GraspError, first_reachable,
                                      propose_grasps, rotation_vector)
from flexbench.execution.path import path_reachable
from flexbench.execution.profile import TrialPhysics, scene_mode
from flexbench.control.osc import relative_quat
from flexbench.geometry import cross, quat_rotate, rotation_vector_quat, transform_points
from flexbench.learn.policy import Policy
from flexbench.objects.model import ArticulatedObject
from flexbench.profiles import ProfileError, load_profile
from flexbench.robots import robot as robot_description

if TYPE_CHECKING:
    from flexbench.execution.recording import RobotRecorder

GraspMode = Literal["grasp", "attach"]
GRASP_MODES: tuple[GraspMode, ...] = ("grasp", "attach")  # friction grasp; TCP welded at the grasp pose
DISTANCE = {"revolute": 0.7, "prismatic": 0.9}  # m from the arm's base to the object's base
YAW_RANGE = {"revolute": (-math.pi / 2, 0.0), "prismatic": (-3 * math.pi / 4, math.pi / 4)}
HANDLE_HEIGHT = 0.3  # m of the handle above the arm's base
CELL_SPACING = 4.0  # m between the trials' cells along y (nothing of one cell reaches the next)
PRE_GRASP = 0.10  # m back from the grasp pose along the approach
# fraction of the approach steps the straight line to the grasp pose takes; the rest hold the target there: the OSC
# lags ~2 cm behind a target moving at 10 cm/s, and the Robotiq closing at that lag took a knob by its edge (MuJoCo)
APPROACH_TRAVEL = 0.6
FORCE_TO_OFFSET = 0.005  # m of OSC target offset per N of policy force
# m of OSC target offset from the TCP per probe direction, re-set every step, so the joint shapes the path: the
# TCP then moves at about kp x offset / kd (6 cm over 40 steps at 5 mm). A target moved along a straight line
# instead made the controller, not the joint, draw the path; offsets of 3 cm opened the 5 N s/m drawers 80 % within
# 40 steps and slid the pads along a bar (measured on MuJoCo). The sideways presses only load the joint: at 2 mm the
# arm's compliance let them bend a Panda's 5 cm drawer path by ~1 mm, which the fit called a hinge of 0.64-0.69 m
# (cabinet_s2_002, 2 of 3 yaws, MuJoCo); at 0.5 mm all three were slides and the doors stayed hinges.
PROBE_OFFSET = {"forward": 0.005, "backward": 0.005, "left": 0.0005, "right": 0.0005}
CLOSED_MARGIN = 0.95  # a gripper past this fraction of its stroke closed on nothing
GRASP_LOST_DISTANCE = 0.05  # m between the TCP and its grasp point on the link
# rho, the largest hinge radius the fit may call (m): PartNet doors and lids are well under it, and the arm's
# compliance bends a probed slide into arcs of ~3 m that the default bound would call hinges (measured, MuJoCo)
MAX_HINGE_RADIUS = 1.0
# A hinge fitted at the radius bound is a slide the bound bent (the authors' rule: prismatic when r > rho); the
# probe's millimetre sideways presses made the BIC prefer such a pinned circle on noise-free paths (MuJoCo).
RADIUS_AT_BOUND = 0.99
IDLE_STATE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)  # what a finished trial shows the policy: valid for either joint type
# Failure reasons are "column: detail"; the results schema counts the part before ":"
# (flexbench.evaluation.results.FAILURE_REASONS).
NO_REACHABLE_GRASP = "no_reachable_grasp"
# grippers whose roll about the held bar the policy phase leaves free (free_about_bar): the Robotiq 2F-85's two soft
# finger drives let a roll open one jaw as it closes the other (UR5e 15 -> 19 of 39 on MuJoCo, 15 -> 21 PyBullet, 16
# -> 19 SAPIEN). The Panda's rigid fingers resist it with their own bodies: free, it gained 1 of 39 on the test split
# but lost 2 of 3 on the real 7179's bottom-hinged door (MuJoCo), so its roll follows the estimated turn.
FREE_ROLL_GRIPPERS = frozenset({"Robotiq85Gripper"})
OFF_PATH = "no grasp stays in IK to {:.0%} open"  # the detail a failed trial gets where path_reachable found none


@dataclass
class ExecConfig:
    """One robot evaluation: robot, backend, grasp mode, physics profile, trials per object and seed, the step
    budgets."""

    robot: str = "panda"
    backend: str = "mujoco"
    grasp: GraspMode = "grasp"
    trials: int = 20
    seed: int = 0
    start_open: float = 0.0
    episode_steps: int = 200
    success_fraction: float = 0.8
    approach_steps: int = 20
    close_steps: int = 10
    probe_steps: int = 40
    yaw_range: tuple[float, float] | None = None  # None: the joint type's range (YAW_RANGE)
    # matched, randomized, native, or NAME_vN (a versioned profile file); flexbench.execution.profile says what
    # each means through an arm
    profile: str = "matched"

    def check(self) -> None:
        """Raise ValueError naming the first bad field."""
        if self.grasp not in GRASP_MODES:
            raise ValueError(f"grasp: expected one of {', '.join(GRASP_MODES)}, got {self.grasp!r}")
        if not 0.0 <= self.start_open < self.success_fraction:
            raise ValueError(f"start_open: expected a fraction in [0, {self.success_fraction}), got {self.start_open}")
        if self.yaw_range is not None and not (len(self.yaw_range) == 2 and self.yaw_range[0] <= self.yaw_range[1]):
            raise ValueError(f"yaw_range: expected (low, high) with low <= high, got {self.yaw_range}")
        for name in ("trials", "episode_steps", "approach_steps", "close_steps", "probe_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        try:
            load_profile(self.profile)
        except ProfileError as exc:
            raise ValueError(f"profile: {exc}") from None
        robot_description(self.robot)


@dataclass
class TrialBatch:
    """The outcome of one object's trials: metrics per trial and a failure reason per trial ("" for a success)."""

    metrics: EpisodeMetrics
    failures: list[str]
    yaw: np.ndarray
    sim_version: str = ""
    phases: dict[str, float] = field(default_factory=dict)
    physics: dict[str, np.ndarray] = field(default_factory=dict)  # each trial's randomized draws (TrialPhysics)


def placement(obj: ArticulatedObject, yaw: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """Object base poses (N, 4) in front of arms whose bases sit at `cell` (N, 3), facing +x: yaw 0 turns the
    handle's outward normal (at the closed configuration) towards the arm."""
    T = obj.link_transform(obj.target_link)
    normal = T[:3, :3] @ obj.handle_normal
    handle = T[:3, :3] @ obj.handle_points.mean(axis=0) + T[:3, 3]
    face = math.pi - math.atan2(normal[1], normal[0])  # the yaw that points the normal along -x
    poses = np.zeros((len(yaw), 4))
    poses[:, :3] = cell
    poses[:, 0] += DISTANCE[obj.joint_type]
    poses[:, 2] += HANDLE_HEIGHT - handle[2]
    poses[:, 3] = face + yaw
    return poses


def build_robot_scene(obj: ArticulatedObject, config: ExecConfig, yaw: np.ndarray) -> Backend:
    """The backend with `len(yaw)` cells, each one arm and the object placed at that trial's yaw (gravity on), the
    object built as the profile says (full, or native: the simulator's own URDF loading; the arm as in full)."""
    cells = np.zeros((len(yaw), 3))
    cells[:, 1] = CELL_SPACING * np.arange(len(yaw))
    poses = placement(obj, yaw, cells)
    objects = tuple(ObjectPlacement(obj, tuple(map(float, p))) for p in poses)
    robots = tuple(RobotPlacement(config.robot, (float(c[0]), float(c[1]), float(c[2]), 0.0)) for c in cells)
    spec = SceneSpec(objects, mode=scene_mode(config.profile), robots=robots)
    return make_scene(config.backend, spec, SimConfig(gravity=True))


def draw_yaws(joint: str, config: ExecConfig, index: int) -> np.ndarray:
    """Each trial's yaw offset from handle-facing, uniform in the configured or the joint type's range (one random
    stream per object and seed)."""
    lo, hi = config.yaw_range or YAW_RANGE[joint]
    trials, seed = config.trials, config.seed
    return np.random.default_rng([seed, index, 0xE8EC]).uniform(lo, hi, trials)


class Execution:
    """The phases of one batch of trials on a built robot scene (module docstring)."""

    def __init__(self, backend: Backend, policy: Policy, config: ExecConfig,
                 recorder: RobotRecorder | None = None) -> None:
        self.backend, self.policy, self.config, self.recorder = backend, policy, config, recorder
        self.view = backend.robots
        self.free_roll = self.view.description.gripper.name in FREE_ROLL_GRIPPERS
        self.n = backend.num_instances
        self.osc = OSC(self.view)
        self.failure = [""] * self.n
        self.active = np.ones(self.n, dtype=bool)
        self.grasp_local = np.zeros((self.n, 7))  # TCP grasp pose in the target link frame
        self.grasp_along = np.zeros((self.n, 3))  # the handle's length direction there (slipping along it is no loss)
        self.lower, self.upper = np.array([o.joint_range for o in backend.objects]).T
        # what a recorder reads after each control step: the phase, the policy's state and force, who still runs
        self.phase = "approach"
        self.policy_state, self.command_force = np.zeros((self.n, 6)), np.zeros((self.n, 3))
        self.running = np.ones(self.n, dtype=bool)

    def fail(self, arms: np.ndarray, reason: str) -> None:
        """Mark trials `arms` failed with `reason` (the first reason a trial gets is kept)."""
        for i in np.flatnonzero(np.isin(np.arange(self.n), arms) & self.active):
            self.failure[i] = reason
        self.active[arms] = False

    def step(self, on_substep: Callable[[int], None] | None = None) -> None:
        """One control step under the OSC; an arm beyond the velocity bound fails as unstable."""
        self.backend.step(on_substep or self.osc.substep_callback())
        bad = np.isin(self.backend.robots.instances, self.view.unstable())
        if bad.any():
            self.fail(np.flatnonzero(bad), "sim_error: unstable simulation (joint velocity beyond bound)")
        if self.recorder is not None:
            self.recorder.capture(self)

    def hold_inactive(self, position: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Targets where failed arms keep their current pose (they stay in the batch, doing nothing)."""
        ee = self.view.ee_poses()
        keep = ~self.active[:, None]
        return np.where(keep, ee[:, :3], position), np.where(keep, ee[:, 3:], quat)

    # ---- phase 1 ----------------------------------------------------------------------------------------------
    def grasp(self) -> None:
        """Find a reachable grasp per trial, set the pre-grasp configuration, approach and close (or weld)."""
        view, desc, cfg = self.view, self.view.description, self.config
        try:
            name = desc.gripper.name
            candidates: list[GraspCandidate] = propose_grasps(self.backend.objects[0], GRIPPER_STROKE[name],
                                                              GRIPPER_TIP[name])
        except GraspError:
            candidates = []
        home = np.tile(desc.home, (self.n, 1))
        chosen, q_pre, goal = first_reachable(view, self.backend.link_poses().copy(), candidates, home, PRE_GRASP)
        # a grasp the arm can hold to the success fraction, on the branch that does, wherever one exists
        path = path_reachable(self.backend, candidates, home, PRE_GRASP, cfg.start_open, cfg.success_fraction,
                              chosen >= 0)
        held = path.chosen >= 0
        chosen[held], q_pre[held], goal[held] = path.chosen[held], path.q_pre[held], path.goal[held]
        self.path = path
        found = chosen >= 0
        for i in np.flatnonzero(found):
            candidate = candidates[chosen[i]]
            self.grasp_local[i] = candidate.pose()
            self.grasp_along[i] = cross(candidate.approach, candidate.closing)
        view.set_joint_state(np.arange(self.n), q_pre,
                             gripper_q=np.tile(desc.gripper.positions(0.0), (self.n, 1)))
        self.fail(np.flatnonzero(~found), f"{NO_REACHABLE_GRASP}: no grasp proposal passed IK")
        start = view.ee_poses().copy()
        for k in range(1, cfg.approach_steps + 1):
            s = min(1.0, k / (APPROACH_TRAVEL * cfg.approach_steps))
            self.osc.set_targets(*self.hold_inactive(start[:, :3] + s * (goal[:, :3] - start[:, :3]), goal[:, 3:]))
            self.step()
        if cfg.grasp == "attach":
            view.attach(np.flatnonzero(self.active))  # the gripper stays open; the close steps settle the weld
        else:
            view.set_gripper(self.active.astype(np.float64))
        self.phase = "close"
        for _ in range(cfg.close_steps):
            self.step()
        self.fail(np.flatnonzero(self.closed_on_nothing()), "grasp_lost: the closed gripper holds nothing")

    def closed_on_nothing(self) -> np.ndarray:
        """Active arms whose driven gripper joints went past CLOSED_MARGIN of their stroke (nothing between the
        pads; their opposite forces cancel in the net finger force, so that is no test); none when welded."""
        if self.config.grasp == "attach":
            return np.zeros(self.n, dtype=bool)
        g = self.view.description.gripper
        driven = [g.joint_names.index(j) for j in g.driven]
        stroke = (self.view.gripper_positions()[:, driven] - np.array(g.open_q)) / (np.array(g.closed_q) - np.array(g.open_q))
        return self.active & (stroke.mean(axis=1) >= CLOSED_MARGIN)

    def grasp_drift(self) -> np.ndarray:
        """Distance (N,) of each TCP from its grasp point on the (moving) target link, across the handle's length
        (pads sliding along a bar still hold it; off a knob's end the gripper closes on nothing, caught apart)."""
        poses = self.backend.link_poses()
        d = self.view.ee_poses()[:, :3] - transform_points(poses, self.grasp_local[:, :3])
        along = quat_rotate(poses[:, 3:], self.grasp_along)
        return np.linalg.norm(d - np.sum(d * along, axis=1, keepdims=True) * along, axis=1)

    def check_grasp(self) -> None:
        lost = self.active & (self.grasp_drift() > GRASP_LOST_DISTANCE)
        self.fail(np.flatnonzero(lost | self.closed_on_nothing()), "grasp_lost: the handle slipped out of the gripper")

    # ---- phase 2 ----------------------------------------------------------------------------------------------
    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Probe with the TCP and fit each trial's joint; returns the estimated axes and origins (N, 3)."""
        names = ProbeConfig().directions
        directions = world_directions(self.backend, names)  # (K, N, 3)
        trajectory = [self.view.ee_poses()[:, :3].copy()]
        self.phase = "probe"
        for name, push in zip(names, directions):
            for _ in range(self.config.probe_steps):
                ee = self.view.ee_poses()
                self.osc.set_targets(*self.hold_inactive(ee[:, :3] + PROBE_OFFSET[name] * push, ee[:, 3:]))
                self.step()
                trajectory.append(self.view.ee_poses()[:, :3].copy())
        self.check_grasp()
        points = np.stack(trajectory, axis=1)
        axes, origins = np.zeros((self.n, 3)), np.zeros((self.n, 3))
        for i in np.flatnonzero(self.active):
            obj = self.backend.objects[i]
            try:
                est = estimate_joint(points[i], FitConfig(max_radius=MAX_HINGE_RADIUS), positive_direction=directions[0, i])
            except (EstimationError, np.linalg.LinAlgError) as exc:
                self.fail(np.array([i]), f"wrong_joint_type: estimation failed ({exc})")
                continue
            joint, axis, origin = est.joint_type, est.axis, est.origin
            if joint == "revolute" and est.radius >= RADIUS_AT_BOUND * MAX_HINGE_RADIUS:
                joint, axis, origin = "prismatic", est.line.direction, est.line.point  # the paper's r > rho rule
                axis = axis if axis @ directions[0, i] >= 0 else -axis
            if joint != obj.joint_type:
                self.fail(np.array([i]), f"wrong_joint_type: estimated {joint}, the object is {obj.joint_type}")
            axes[i], origins[i] = axis, origin
        return axes, origins

    # ---- phase 3 ----------------------------------------------------------------------------------------------
    def run_policy(self, axes: np.ndarray, origins: np.ndarray) -> EpisodeMetrics:
        """Policy forces through the OSC until success or the step cap; the episode metrics of every trial."""
        self.start_policy(axes, origins)
        for _ in range(self.config.episode_steps):
            if not self.running.any():
                break
            self.policy_step(self.policy.act(self.observe()))
        return self.policy_metrics()

    def start_policy(self, axes: np.ndarray, origins: np.ndarray) -> None:
        """Begin phase 3 on the estimated axes and origins (N, 3): the TCP's start pose and the trials' sums
        (`observe` and `policy_step` drive it, from `run_policy` or from outside: flexbench.envs.robot)."""
        view, n = self.view, self.n
        self.axes, self.origins = axes, origins
        self.revolute = np.array([o.joint_type == "revolute" for o in self.backend.objects])
        self.p0 = view.ee_poses()[:, :3].copy()
        self.quat0 = view.ee_poses()[:, 3:].copy()
        self.radial0 = self.radial(self.p0)
        self.success = np.zeros(n, dtype=bool)
        self.length = np.zeros(n)
        self.peak, self.force_sum, self.work, self.chi_sum = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        self.running = self.active.copy()
        self.phase, self.policy_state = "policy", np.zeros((n, 6))
        self.on_path = self.path.chosen >= 0

    def follow_path(self, p: np.ndarray) -> None:
        """The OSC's null-space posture of each arm with a grasp path: the path's configuration interpolated at the
        point of its TCP polyline nearest the TCP at `p` (N, 3), so the redundancy keeps the arm on the branch that
        reaches the far end."""
        arms = np.flatnonzero(self.on_path)
        tcp, q = self.path.tcp[arms], self.path.q[arms]
        a, ab = tcp[:, :-1], np.diff(tcp, axis=1)
        t = np.clip(np.sum((p[arms, None] - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-12), 0.0, 1.0)
        segment = np.argmin(np.linalg.norm(a + t[..., None] * ab - p[arms, None], axis=2), axis=1)
        rows, s = np.arange(len(arms)), t[np.arange(len(arms)), segment][:, None]
        self.osc.posture[arms] = (1.0 - s) * q[rows, segment] + s * q[rows, segment + 1]

    def radial(self, p: np.ndarray) -> np.ndarray:
        """The vectors (N, 3) from the estimated axes to points `p`, across the axes."""
        r = p - self.origins
        return r - np.sum(r * self.axes, axis=1, keepdims=True) * self.axes

    def observe(self) -> np.ndarray:
        """The policy's state (N, 6) from the TCP now: [h, radial] (revolute) or [h, p - p0] (prismatic) on the
        estimate, IDLE_STATE for trials that stopped (a view of `policy_state`, rewritten every call)."""
        p = self.view.ee_poses()[:, :3]
        states = self.policy_state
        states[:, :3], states[:, 3:] = self.axes, np.where(self.revolute[:, None], self.radial(p), p - self.p0)
        states[~self.running] = IDLE_STATE
        return states

    def policy_step(self, force: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step of world forces `force` (N, 3; none for stopped trials) as OSC targets ahead of the
        TCP, the grasp checked, success and the sums updated; returns the TCP's displacement (N, 3) and the
        joint's change (N,) over the step."""
        cfg, view, running, axes = self.config, self.view, self.running, self.axes
        p = view.ee_poses()[:, :3].copy()
        q_before = self.backend.joint_positions().copy()
        radial = self.radial(p)
        force = self.command_force = np.where(running[:, None], force, 0.0)
        # the hand turns with the estimated hinge: the angle the TCP has swept about the estimated axis
        angle = np.where(self.revolute, np.arctan2(np.sum(cross(self.radial0, radial) * axes, axis=1),
                                                   np.sum(self.radial0 * radial, axis=1)), 0.0)
        turn = rotation_vector_quat(angle[:, None] * axes)
        quat = relative_quat(turn, self.quat0 * np.array([1.0, -1.0, -1.0, -1.0]))  # turn * quat0
        if self.free_roll:
            quat = free_about_bar(quat, view.ee_poses()[:, 3:])
        self.follow_path(p)
        self.osc.set_targets(*self.hold_inactive(p + FORCE_TO_OFFSET * force, quat))
        self.step()
        self.check_grasp()
        dx = view.ee_poses()[:, :3] - p
        dq = self.backend.joint_positions() - q_before
        norm = np.linalg.norm(force, axis=1)
        cos = np.einsum("ni,ni->n", force, dx) / np.maximum(norm * np.linalg.norm(dx, axis=1), 1e-12)
        live = running & self.active
        self.length += live
        self.peak = np.where(live, np.maximum(self.peak, norm), self.peak)
        self.force_sum += np.where(live, norm, 0.0)
        self.work += np.where(live, np.einsum("ni,ni->n", force, dx), 0.0)
        self.chi_sum += np.where(live, np.sign(dq) * cos, 0.0)
        opened = live & (self.open_fraction() >= cfg.success_fraction)
        self.success |= opened
        running &= self.active & ~opened
        return dx, dq

    def policy_metrics(self) -> EpisodeMetrics:
        """End phase 3: trials still running time out; the episode metrics of every trial."""
        n, length = self.n, self.length
        self.fail(np.flatnonzero(self.running), "timeout")
        steps = np.maximum(length, 1.0)
        nan = np.where(length > 0, 1.0, np.nan)
        return EpisodeMetrics(self.success, np.where(length > 0, length, self.config.episode_steps).astype(np.int64),
                              np.full(n, np.nan), self.chi_sum / steps * nan, self.peak * nan,
                              self.force_sum / steps * nan, self.work * nan, self.open_fraction())

    def reasons(self, success: np.ndarray) -> list[str]:
        """Each trial's failure reason ("" for a success); one that had a grasp but none that IK holds to the
        success fraction says so (`OFF_PATH`): reach, not grip, is then the likely cause of the loss or timeout."""
        reasons = ["" if ok else (self.failure[i] or "timeout") for i, ok in enumerate(success)]
        for i in np.flatnonzero(self.path.chosen < 0):
            if reasons[i] and not reasons[i].startswith(NO_REACHABLE_GRASP):
                reasons[i] += ("; " if ":" in reasons[i] else ": ") + OFF_PATH.format(self.config.success_fraction)
        return reasons

    def open_fraction(self) -> np.ndarray:
        return np.clip((self.backend.joint_positions() - self.lower) / (self.upper - self.lower), 0.0, 1.0)


def free_about_bar(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Orientation targets (N, 4) w, x, y, z: `target` less its rotation from `current` about each hand's y axis
    (the TCP frame has z along the approach and x along the jaws' closing line, so y runs along the held bar). Two
    jaws on a bar resist a roll about it only by friction times the bar's half-thickness (~0.15 N m at the
    Robotiq's ~12 N per pad); the OSC turning the hand by the estimated angle, 2-3 deg behind the door's true one,
    built a 5-8 deg roll that unloaded one Robotiq pad (its fingers are driven apart, one opened as the other
    closed) and the bar rolled out within ~5 steps (MuJoCo, UR5e). With the roll free the bar turns between the
    pads as in a pivot grip (the hand keeps its roll; the OSC's damping stays) and the squeeze holds."""
    rv = rotation_vector(target, current)  # world frame
    along = quat_rotate(current, np.tile([0.0, 1.0, 0.0], (len(current), 1)))
    rv = rv - np.sum(rv * along, axis=1, keepdims=True) * along
    return relative_quat(rotation_vector_quat(rv), current * np.array([1.0, -1.0, -1.0, -1.0]))  # step * current


def execute_object(policy: Policy, obj: ArticulatedObject, config: ExecConfig, index: int = 0,
                   recorder: RobotRecorder | None = None, layout: tuple[int, int] = (0, 1)) -> TrialBatch:
    """`config.trials` robot trials on `obj`: a recorded failure with its reason for every trial that fails,
    including a scene the simulator refuses or a step it raises on (`sim_error`), never an exception. With a
    `recorder`, every control step of the trials that ran is recorded (flexbench.execution.recording). Under a
    randomized profile the trials draw what the force-space evaluation's episodes at `layout` draw (TrialPhysics)."""
    config.check()
    yaw = draw_yaws(obj.joint_type, config, index)
    n = config.trials
    physics = TrialPhysics(config.profile, obj.joint_type, n, policy.max_force, config.seed, layout)
    try:
        backend = build_robot_scene(obj, config, yaw)
    except BackendError as exc:
        return refused(n, config, f"sim_error: {exc}", yaw)
    try:
        physics.apply(backend)
        run = Execution(backend, physics.policy(policy), config, recorder)
        if recorder is not None:
            recorder.begin_batch()
        set_open_fraction(backend, config.start_open)
        run.grasp()
        axes, origins = run.estimate()
        metrics = run.run_policy(axes, origins)
        failures = run.reasons(metrics.success)
        if recorder is not None:
            recorder.end_batch(obj, config, yaw, backend.simulator_version(), failures, metrics.chi)
        return TrialBatch(metrics, failures, yaw, backend.simulator_version(), physics=physics.draws)
    except BackendError as exc:
        return refused(n, config, f"sim_error: {exc}", yaw)
    finally:
        backend.close()


def refused(n: int, config: ExecConfig, reason: str, yaw: np.ndarray) -> TrialBatch:
    """Every trial of a scene that could not run, as failures with `reason` (metrics empty)."""
    nan = np.full(n, np.nan)
    metrics = EpisodeMetrics(np.zeros(n, dtype=bool), np.full(n, config.episode_steps), nan, nan, nan, nan, nan, nan)
    return TrialBatch(metrics, [reason] * n, yaw)

