"""Recorded positions are in each episode's own frame (the object's base, world axes), and recordings written by
the previous step schema (version 1, positions in the scene world) still load, validate, recover and export."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flexbench.episodes import McapEpisodes
from flexbench.episodes.lerobot import export_lerobot
from flexbench.geometry import rotate_yaw, transform_points
from flexbench.recording import McapRecorder
from flexbench.recording.recover import recover
from flexbench.recording.validate import validate

V1_RECORDING = Path(__file__).parent / "data" / "recording_step_v1.mcap"  # written by flexbench's v1 recorder


@pytest.fixture(scope="module", params=["two objects a slot", "one object a slot"])
def grid_recording(tmp_path_factory, request) -> tuple[Path, list]:
    """Four slots on MuJoCo, of two objects each (eight instances on the scene grid, several metres apart: the env
    gathers each slot's active instance) or of one each (slot s is instance s: the env passes the backend's reads
    as they are)."""
    from flexbench.envs.force_space import EnvConfig, ForceSpaceEnv
    from flexbench.learn.policy import AnalyticPolicy
    from flexbench.objects.splits import load_split_objects

    objects = [o for o in load_split_objects("default", "test") if o.joint_type == "prismatic"][:2]
    path = tmp_path_factory.mktemp("frame") / "grid.mcap"
    slots = None if request.param == "two objects a slot" else [[0], [1], [0], [1]]
    env = ForceSpaceEnv(objects, EnvConfig(joint="prismatic", num_envs=4, episode_steps=8, frame="world"), "mujoco",
                        slot_objects=slots, seed=3)
    try:
        with McapRecorder(path, {"test": "frame"}, viewer_every=2) as recorder:
            env.recorder = recorder
            env.reset(seed=3)
            policy = AnalyticPolicy("prismatic", env.config.max_force)
            while env.running.any():
                env.step(policy.act(env.world_state))
    finally:
        env.close()
    return path, objects


def test_positions_are_in_the_episode_frame(grid_recording):
    path, objects = grid_recording
    by_id = {o.anno_id: o for o in objects}
    assert validate(path) == []
    with McapEpisodes(path) as episodes:
        assert len(episodes) == 4
        origins = np.array([e.meta.origin for e in episodes.infos])
        assert np.linalg.norm(origins, axis=1).max() > 1.0  # the instances really stand apart on the grid
        for episode in episodes:
            assert episode.frame == "episode"
            obj, yaw = by_id[episode.meta.object_id], episode.meta.object_pose[3]
            assert episode.meta.object_pose[:3] == (0.0, 0.0, 0.0)
            # the force point is a handle point of the object carried by the recorded link pose...
            handles = transform_points(np.repeat(episode.link_pose[:1], len(obj.handle_points), 0), obj.handle_points)
            assert np.min(np.linalg.norm(handles - episode.point[0], axis=1)) < 1e-9
            # ...and lies on the object: inside its closed base-frame bounding box once the yaw is undone, and
            # within the joint's travel of it as the drawer opens
            local = rotate_yaw(np.full(len(episode), -yaw), episode.point)
            assert (local[0] >= obj.bbox_min - 0.05).all() and (local[0] <= obj.bbox_max + 0.05).all()
            travel = obj.joint_range[1] - obj.joint_range[0] + 0.05
            assert (local >= obj.bbox_min - travel).all() and (local <= obj.bbox_max + travel).all()
            # /tf follows the same frame: the link starts within the object's reach of the episode origin
            reach = np.linalg.norm(np.maximum(np.abs(obj.bbox_min), np.abs(obj.bbox_max))) + travel
            assert np.linalg.norm(episode.link_pose[:, :3], axis=1).max() <= reach


def test_export_carries_the_episode_frame(grid_recording, tmp_path):
    path, _ = grid_recording
    export_lerobot(path, tmp_path / "out")
    extra = json.loads((tmp_path / "out/meta/flexbench.json").read_text())
    with McapEpisodes(path) as episodes:
        by_index = {i.meta.index: i for i in episodes.infos}
    for row in extra["episodes"]:
        info = by_index[row["flexbench_index"]]
        assert row["frame"] == "episode" and row["origin"] == list(info.meta.origin)
        assert row["object_pose"] == list(info.meta.object_pose)


def test_a_version_1_recording_still_loads_validates_recovers_and_exports(tmp_path):
    assert validate(V1_RECORDING) == []
    with McapEpisodes(V1_RECORDING) as episodes:
        assert len(episodes) == 4 and episodes.run["step_schema"] == "flexbench.Step v1"
        loaded = list(episodes)
    for episode in loaded:
        assert episode.frame == "scene" and episode.meta.origin == (0.0, 0.0, 0.0) and len(episode) == 7
        assert np.isfinite(episode.point).all() and episode.force[0].tolist() == [0.0, 0.0, 0.0]
    assert max(np.abs(e.link_pose[0, :2]).max() for e in loaded) > 1.0  # scene-world positions, as written
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(V1_RECORDING.read_bytes()[:-300])
    report = recover(truncated, tmp_path / "recovered.mcap")
    assert sorted(report.kept) == [0, 1, 2, 3] and validate(tmp_path / "recovered.mcap") == []
    with McapEpisodes(tmp_path / "recovered.mcap") as episodes:
        for before, after in zip(loaded, episodes):
            assert after.frame == "scene" and np.array_equal(before.point, after.point)
    export_lerobot(V1_RECORDING, tmp_path / "out")
    extra = json.loads((tmp_path / "out/meta/flexbench.json").read_text())
    assert {row["frame"] for row in extra["episodes"]} == {"scene"}
