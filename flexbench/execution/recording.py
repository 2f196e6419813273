"""Robot episodes to MCAP: every control step of every trial of `flexbench.execution`, one file per evaluation.

A file is a flexbench recording (`flexbench dataset validate` reads it): `/flexbench/step` carries each step as a
`flexbench.records.StepRecord` row (the policy's state and commanded force, zero before the policy phase; the TCP as
the point; the object's joint and target link; reward 0; success = past the success opening), with one
`flexbench.episode` Metadata record per trial; the episode frame is the arm's base. On top of that:
- `/flexbench/robot` (`flexbench.RobotStep`, protobuf): phase (approach, close, probe, policy), arm joint positions
  and velocities, gripper joint positions, TCP pose and the OSC target pose (x, y, z in the episode frame, qw, qx,
  qy, qz), the commanded force and the contact force on the fingers (N, world axes), whether the trial still runs;
- `/tf` (`foxglove.FrameTransforms`, the viewer's schema) every step: episode -> the URDF root, every URDF joint's
  parent -> child link at its recorded position, and episode -> target_link, so Foxglove draws the arm from the
  attached URDF (`robots/<name>/robot.urdf`, read from the URDF exporter's cache) and the handle's link;
- one `flexbench.robot_episode` Metadata record per trial: its failure reason ("" for a success) and its grasp
  events (the control step its gripper closed at, the step the grasp was checked, the last step the trial ran; -1
  for events it never reached).
The robot topics are encoded with the protobuf runtime, message by message, when a scene's trials end (the fixed
layout fast path of `flexbench.recording` covers `/flexbench/step` only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from flexbench.backends.base import SimConfig
from flexbench.cache import user_cache_dir
from flexbench.geometry import matrix_to_quat
from flexbench.objects.model import joint_motion
from flexbench.objects.limits import MAX_ANGLE_RAD
from flexbench.objects.urdf import UrdfObject, parse_urdf
from flexbench.robots import robot as robot_description
from flexbench.records import STEP_RECORD_FIELDS, EpisodeMeta, StepRecord
from flexbench.recording.episode_file import EpisodeFile
from flexbench.recording.recorder import run_metadata
from flexbench.recording.writer import MessageBlock
from flexbench.recording.viewer import EPISODE_FRAME, LINK_FRAME, TF_TOPIC, viewer_schemas

if TYPE_CHECKING:
    from flexbench.execution.executor import ExecConfig
    from flexbench.objects.model import ArticulatedObject

ROBOT_TOPIC = "/flexbench/robot"
ROBOT_SCHEMA_NAME = "flexbench.RobotStep"
ROBOT_EPISODE_METADATA = "flexbench.robot_episode"
PHASES = ("approach", "close", "probe", "policy")
# flexbench.RobotStep: (name, protobuf type, repeated)
_ROBOT_FIELDS = (("episode", "fixed32", False), ("step", "fixed32", False), ("phase", "string", False),
                 ("arm_q", "double", True), ("arm_qd", "double", True), ("gripper_q", "double", True),
                 ("ee_pose", "double", True), ("osc_target", "double", True), ("force", "double", True),
                 ("finger_force", "double", True), ("running", "bool", False))


class RobotRecordingError(ValueError):
    """The robot's URDF could not be found or exported (the recording needs it for /tf and its attachment)."""


def robot_file_descriptor_set() -> bytes:
    """The serialized FileDescriptorSet of flexbench.RobotStep (the MCAP schema data)."""
    proto = descriptor_pb2.FileDescriptorProto(name="flexbench/robot_step.proto", package="flexbench", syntax="proto3")
    message = proto.message_type.add(name="RobotStep")
    F = descriptor_pb2.FieldDescriptorProto
    kinds = {"fixed32": F.TYPE_FIXED32, "double": F.TYPE_DOUBLE, "bool": F.TYPE_BOOL, "string": F.TYPE_STRING}
    for number, (name, kind, repeated) in enumerate(_ROBOT_FIELDS, start=1):
        message.field.add(name=name, number=number, type=kinds[kind],
                          label=F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL)
    return descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()


def robot_message_class() -> type:
    """A protobuf class for flexbench.RobotStep built from its schema data."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(robot_file_descriptor_set()).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(ROBOT_SCHEMA_NAME))


def cached_robot_urdf(name: str) -> Path:
    """The robot's URDF as the exporter wrote it ($XDG_CACHE_HOME or ~/.cache, flexbench/robots/<name>-robosuite
    <version>-<hash>/robot.urdf; the newest when several hashes are there). PyBullet and SAPIEN robot scenes write
    it: when it is missing, a one-arm PyBullet scene (through the backend registry) exports it."""
    root = user_cache_dir("robots")
    pattern = f"{name}-robosuite{version('robosuite')}-*/robot.urdf"
    if not any(root.glob(pattern)):
        from flexbench.robots.check import make_robot_scene

        make_robot_scene("pybullet", name, np.zeros((1, 4))).close()
    found = sorted(root.glob(pattern), key=lambda p: p.stat().st_mtime)
    if not found:
        raise RobotRecordingError(f"{root}: no exported URDF of {name!r} (the PyBullet robot scene wrote none)")
    return found[-1]


def read_robot_urdf(name: str) -> tuple[Path, str, UrdfObject]:
    """The exporter's URDF of robot `name`: its path, its text and its parsed tree (a robot's hinges may span
    -2 pi .. 2 pi, the UR5e's, past an articulated object's 2 pi range limit)."""
    path = cached_robot_urdf(name)
    text = path.read_text()
    return path, text, parse_urdf(text, path, revolute_range_limit=2 * MAX_ANGLE_RAD)[0]


@dataclass
class TrialSteps:
    """The control steps of one batch of trials, each array (T, N, ...) once stacked."""

    columns: dict[str, list[np.ndarray]] = field(default_factory=dict)
    phases: list[str] = field(default_factory=list)

    def add(self, phase: str, **values: np.ndarray) -> None:
        """Append one control step: its phase and every trial's values."""
        self.phases.append(phase)
        for name, value in values.items():
            self.columns.setdefault(name, []).append(np.array(value, dtype=np.float64))

    def stacked(self) -> dict[str, np.ndarray]:
        """Each column as one array (T, N, ...)."""
        return {name: np.stack(rows) for name, rows in self.columns.items()}


class RobotRecorder:
    """Record robot trials to `path`: `begin_batch` before a scene's trials, `capture` after every control step
    (called by the executor), `end_batch` with their outcome; `close()` finishes the file."""

    def __init__(self, path: str | Path, robot: str, run_meta: dict) -> None:
        self.urdf_path, text, self.urdf = read_robot_urdf(robot)
        desc = robot_description(robot)
        self.joint_names = (*desc.arm_joint_names, *desc.gripper.joint_names)  # arm_q then gripper_q
        attachments = {f"robots/{robot}/robot.urdf": text.encode()}
        self._file = RobotEpisodeFile(path, run_metadata({"robot": robot, **run_meta}, 0), attachments)
        self.steps = TrialSteps()
        self.episodes_written = 0

    def begin_batch(self) -> None:
        """Start a new scene's trials (their steps are kept until `end_batch`)."""
        self.steps = TrialSteps()

    def capture(self, run) -> None:
        """One control step of `run` (an `flexbench.execution.executor.Execution`), every trial at once."""
        view, backend = run.view, run.backend
        self.steps.add(run.phase, arm_q=view.arm_positions(), arm_qd=view.arm_velocities(),
                       gripper_q=view.gripper_positions(), ee_pose=view.ee_poses(),
                       osc_target=np.concatenate([run.osc.target_position, run.osc.target_quat], axis=1),
                       force=run.command_force, finger_force=view.finger_contact_forces(),
                       state=run.policy_state, q=backend.joint_positions(), qd=backend.joint_velocities(),
                       link_pose=backend.link_poses(), open_fraction=run.open_fraction(),
                       running=run.active & run.running)

    def end_batch(self, obj: ArticulatedObject, config: ExecConfig, yaw: np.ndarray, sim_version: str,
                  failures: list[str], chi: np.ndarray) -> None:
        """Write the batch's trials on `obj` (one episode each, in trial order) with their failure reasons."""
        from flexbench.execution.executor import CELL_SPACING, placement

        if not self.steps.phases:
            return
        data, phases = self.steps.stacked(), self.steps.phases
        T = len(phases)
        poses = placement(obj, yaw, np.zeros((len(yaw), 3)))  # the object's base relative to its arm's base
        metas = [EpisodeMeta(self.episodes_written + i, config.seed, config.backend, sim_version, obj.anno_id,
                             obj.category, obj.joint_type, (0.0, CELL_SPACING * i, 0.0), tuple(map(float, poses[i])))
                 for i in range(len(yaw))]
        dt, success_fraction = SimConfig().control_dt, config.success_fraction
        closing = [k for k, phase in enumerate(phases) if phase == "close"]
        for i, meta in enumerate(metas):
            origin = np.array(meta.origin)
            rows = StepRecord(t=dt * np.arange(1, T + 1), state=data["state"][:, i], force=data["force"][:, i],
                              point=data["ee_pose"][:, i, :3] - origin, reward=np.zeros(T), q=data["q"][:, i],
                              qd=data["qd"][:, i], link_pose=data["link_pose"][:, i].copy(),
                              success=data["open_fraction"][:, i] >= success_fraction,
                              active=data["running"][:, i] > 0)
            rows.link_pose[:, :3] -= origin
            ran = np.flatnonzero(rows.active)
            # grasp events of a trial that took part in them, else -1: closed, checked, last step it ran
            closed_at, checked_at = (closing[0], closing[-1]) if closing and rows.active[closing[0]] else (-1, -1)
            stopped = int(ran[-1]) if len(ran) else -1
            # the episode record takes a finite chi: 0 for a trial that never reached the policy (see its failure)
            log_ns = self._file.write_steps(rows, meta, i, not failures[i], float(np.nan_to_num(chi[i])))
            trial = {k: v[:, i].copy() for k, v in data.items()}
            trial["ee_pose"][:, :3] -= origin
            trial["osc_target"][:, :3] -= origin
            self._file.write_robot(meta.index, log_ns, phases, trial, rows.link_pose, self.urdf, self.joint_names)
            self._file.add_robot_episode(meta.index, failures[i], closed_at, checked_at, stopped)
            self.episodes_written += 1

    def close(self) -> None:
        """Finish the file (summary and index)."""
        self._file.close()

    def __enter__(self) -> RobotRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RobotEpisodeFile(EpisodeFile):
    """An `EpisodeFile` (no fixed-rate viewer topics) with the robot's `/flexbench/robot` and per-step `/tf`."""

    def __init__(self, path: str | Path, run_record: dict[str, str], attachments: dict[str, bytes]) -> None:
        super().__init__(path, run_record, attachments, viewer_every=0)
        tf_name, tf_data = viewer_schemas()[TF_TOPIC]
        self._tf = self._writer.add_channel(TF_TOPIC, "protobuf", self._writer.add_schema(tf_name, "protobuf", tf_data))
        schema = self._writer.add_schema(ROBOT_SCHEMA_NAME, "protobuf", robot_file_descriptor_set())
        self._robot = self._writer.add_channel(ROBOT_TOPIC, "protobuf", schema)
        self._robot_class = robot_message_class()
        self._sequence = 0

    def write_steps(self, rows: StepRecord, meta: EpisodeMeta, instance: int, success: bool, chi: float) -> np.ndarray:
        """Write one episode's step rows and its episode record; returns their log times (ns)."""
        records = self._layout.template(len(rows))
        for f in STEP_RECORD_FIELDS:
            records[f.name] = getattr(rows, f.name)
        self.write_episodes(records.view(np.uint8).reshape(len(rows), -1), [meta], [instance], [success], [chi],
                            [len(rows)])
        return records["log_time"].copy()

    def write_robot(self, episode: int, log_ns: np.ndarray, phases: list[str], data: dict[str, np.ndarray],
                    link_pose: np.ndarray, urdf: UrdfObject, joint_names: tuple[str, ...]) -> None:
        """The episode's `/flexbench/robot` and `/tf` messages at the step rows' log times, one chunk."""
        robot, tf = [], []
        for k, (log, phase) in enumerate(zip(log_ns.tolist(), phases)):
            msg = self._robot_class(episode=episode, step=k, phase=phase, running=bool(data["running"][k]))
            for name in ("arm_q", "arm_qd", "gripper_q", "ee_pose", "osc_target", "force", "finger_force"):
                getattr(msg, name).extend(data[name][k].tolist())
            robot.append((self._sequence + k, log, log, msg.SerializeToString()))
            frames = _transforms(log, urdf, joint_names, data, k, link_pose[k])
            tf.append((self._sequence + k, log, log, frames.SerializeToString()))
        self._sequence += len(phases)  # both channels carry one message per step: the same sequence
        self._writer.add_chunk([MessageBlock.from_messages(self._robot, robot),
                                MessageBlock.from_messages(self._tf, tf)])
        self._writer.flush()

    def add_robot_episode(self, episode: int, failure: str, closed_at: int, checked_at: int, stopped_at: int) -> None:
        """The trial's `flexbench.robot_episode` record: failure reason and grasp events (control steps)."""
        self._writer.add_metadata(ROBOT_EPISODE_METADATA, {
            "episode": str(episode), "failure": failure, "gripper_closed_step": str(closed_at),
            "grasp_checked_step": str(checked_at), "stopped_step": str(stopped_at)})
        self._writer.flush()


def _transforms(log_ns: int, urdf: UrdfObject, joint_names: tuple[str, ...], data: dict[str, np.ndarray], k: int,
                link_pose: np.ndarray) -> FrameTransforms:
    """Step k's frame tree: episode -> URDF root (the arm's base is the episode frame), every joint's parent ->
    child at the recorded joint positions, episode -> target_link."""
    values = dict(zip(joint_names, np.concatenate([data["arm_q"][k], data["gripper_q"][k]]).tolist()))
    msg = FrameTransforms()
    sec, nsec = divmod(log_ns, 1_000_000_000)

    def add(parent: str, child: str, position, quat_wxyz) -> None:
        t = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
        t.timestamp.seconds, t.timestamp.nanos = sec, nsec
        t.translation.x, t.translation.y, t.translation.z = map(float, position)
        t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z = map(float, quat_wxyz)

    add(EPISODE_FRAME, urdf.root, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    for joint in urdf.joints:
        T = joint.origin @ joint_motion(joint, values.get(joint.name, 0.0))
        add(joint.parent, joint.child, T[:3, 3], matrix_to_quat(T[:3, :3]))
    add(EPISODE_FRAME, LINK_FRAME, link_pose[:3], link_pose[3:])
    return msg
