"""Robot episodes to MCAP: two short Panda trials on MuJoCo, read back with the official mcap reader, every
message decoded with its schema, the arm's /tf tree and the URDF attachment checked, `dataset validate` passing."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.execution import ExecConfig, execute_object
from flexbench.execution.recording import (PHASES, ROBOT_EPISODE_METADATA, ROBOT_TOPIC, RobotRecorder,
                                           cached_robot_urdf)
from flexbench.geometry import quat_to_matrix
from flexbench.learn.policy import AnalyticPolicy
from flexbench.objects.loader import load_object
from flexbench.objects.splits import load_split
from flexbench.objects.urdf import parse_urdf
from flexbench.recording.schema import EPISODE_METADATA, STEP_TOPIC
from flexbench.recording.validate import validate
from flexbench.recording.viewer import TF_TOPIC

CONFIG = ExecConfig(robot="panda", backend="mujoco", trials=2, approach_steps=10, close_steps=5, probe_steps=8,
                    episode_steps=12, yaw_range=(-0.3, 0.1))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two Panda trials on a bundled drawer recorded to one file; the batch and the file's path."""
    entry = next(e for e in load_split("default", "test") if e.id == "cabinet_s2_000")
    cabinet = load_object(entry.path, target_link=entry.link, joint_type=entry.joint_type, scale=entry.scale,
                          category=entry.category)
    path = tmp_path_factory.mktemp("robot") / "robot.mcap"
    with RobotRecorder(path, "panda", {"command": "test"}) as recorder:
        batch = execute_object(AnalyticPolicy(), cabinet, CONFIG, recorder=recorder)
    return batch, path


def _matrix(transform) -> np.ndarray:
    """4x4 of a decoded foxglove.FrameTransform."""
    r, t = transform.rotation, transform.translation
    out = np.eye(4)
    out[:3, :3] = quat_to_matrix(np.array([r.w, r.x, r.y, r.z]))
    out[:3, 3] = t.x, t.y, t.z
    return out


def _frame_in_episode(tree: dict, frame: str) -> np.ndarray:
    """`frame` in the episode frame, composed along a /tf message's parent links."""
    out = np.eye(4)
    while frame != "episode":
        frame, transform = tree[frame]
        out = transform @ out
    return out


def test_every_message_decodes_and_the_arm_has_its_frames(recording):
    batch, path = recording
    urdf, _ = parse_urdf(cached_robot_urdf("panda").read_text(), cached_robot_urdf("panda"))
    steps_per_trial = CONFIG.approach_steps + CONFIG.close_steps + 4 * CONFIG.probe_steps
    counts: dict[str, int] = {}
    phases, frames, forces, tcp, trees = set(), set(), [], {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == ROBOT_TOPIC:
                phases.add(decoded.phase)
                assert (len(decoded.arm_q), len(decoded.ee_pose), len(decoded.osc_target)) == (7, 7, 7)
                forces.append(list(decoded.force))
                tcp[(decoded.episode, message.log_time)] = np.array(decoded.ee_pose[:3])
            elif channel.topic == TF_TOPIC:
                frames |= {(t.parent_frame_id, t.child_frame_id) for t in decoded.transforms}
                trees[message.log_time] = {t.child_frame_id: (t.parent_frame_id, _matrix(t))
                                           for t in decoded.transforms}
                assert all(t.timestamp.seconds * 10**9 + t.timestamp.nanos == message.log_time
                           for t in decoded.transforms)
        f.seek(0)
        reader = make_reader(f)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
    assert counts[STEP_TOPIC] == counts[ROBOT_TOPIC] == counts[TF_TOPIC] >= 2 * steps_per_trial
    assert phases == set(PHASES)  # the first trial reaches the policy (the second finds no reachable grasp)
    assert {(j.parent, j.child) for j in urdf.joints} <= frames  # every arm and finger link is in the /tf tree
    assert ("episode", urdf.root) in frames and ("episode", "target_link") in frames
    # the /tf tree at each step puts the URDF's TCP link where the robot message says the TCP was
    assert max(np.abs(_frame_in_episode(trees[log], "eef")[:3, 3] - p).max() for (_, log), p in tcp.items()) < 1e-9
    assert {episode for episode, _ in tcp} == {0, 1}
    assert attachments["robots/panda/robot.urdf"] == cached_robot_urdf("panda").read_bytes()
    robot_records = [m for name, m in metadata if name == ROBOT_EPISODE_METADATA]
    assert [r["failure"] for r in robot_records] == batch.failures
    closed = [int(r["gripper_closed_step"]) for r in robot_records]  # -1: the trial with no grasp never closed
    assert closed == [CONFIG.approach_steps if not f.startswith("no_reachable_grasp: no grasp") else -1 for f in batch.failures]
    assert len([m for name, m in metadata if name == EPISODE_METADATA]) == 2
    assert np.abs(np.array(forces)).max() > 0  # the policy's commanded forces are on the robot messages


def test_dataset_validate_accepts_the_robot_recording(recording):
    _, path = recording
    assert validate(path) == []
    result = CliRunner().invoke(app, ["dataset", "validate", str(path)])
    assert result.exit_code == 0, result.output


def test_cli_robot_eval_records_a_valid_file(recording, tmp_path):
    """`flexbench eval --robot panda --record FILE` writes one episode per trial that `dataset validate` accepts."""
    out = tmp_path / "eval.mcap"
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic:prismatic", "--robot", "panda", "--split", "train",
                                      "--trials", "1", "--seeds", "1", "--out", str(tmp_path), "--record", str(out)])
    assert result.exit_code == 0, result.output
    assert validate(out) == []
    with open(out, "rb") as f:
        metadata = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    run = next(m for name, m in metadata if name == "flexbench.run")
    assert (run["robot"], run["command"]) == ("panda", "eval")
    assert len([1 for name, _ in metadata if name == ROBOT_EPISODE_METADATA]) == 1


def test_cli_record_without_a_robot_is_bad_input(tmp_path):
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic", "--record", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2
    assert "--record needs --robot" in result.output


def test_a_missing_urdf_is_exported_into_the_cache(tmp_path, monkeypatch):
    """With an empty cache the recorder has the robot's URDF exported (a one-arm PyBullet scene) and reads it."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    path = cached_robot_urdf("panda")
    assert path.is_relative_to(tmp_path / "flexbench" / "robots")
    urdf, _ = parse_urdf(path.read_text(), path)
    assert {"joint1", "joint7", "finger_joint1"} <= {j.name for j in urdf.joints}


@pytest.mark.parametrize("robot", ["ur5e", "kinova3"])
def test_recorder_reads_every_robots_urdf(tmp_path, robot):
    """A UR5e's +-2 pi joints (a 4 pi range, past an object's 2 pi limit) and Kinova's continuous joints load."""
    with RobotRecorder(tmp_path / "r.mcap", robot, {"command": "test"}) as recorder:
        assert len(recorder.urdf.joints) >= 6
