"""McapRecorder round trips: synthetic batched episodes and real ones on every backend read back identical, through
flexbench's reader, mcap's own readers and the protobuf schemas Foxglove decodes with."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.episodes import McapEpisodes
from flexbench.geometry import quat_rotate
from flexbench.records import STEP_RECORD_FIELDS, StepRecord
from flexbench.recording import EpisodeMeta, McapRecorder
from flexbench.recording.schema import STEP_SIZE, step_message_class
from flexbench.recording.validate import validate
from flexbench.recording.viewer import ARROW_M_PER_N

FIELDS = tuple(f.name for f in STEP_RECORD_FIELDS)


def random_rows(rng: np.random.Generator, n: int, t: float) -> StepRecord:
    pose = rng.normal(size=(n, 7))
    pose[:, 3:] /= np.linalg.norm(pose[:, 3:], axis=1, keepdims=True)
    return StepRecord(t=np.full(n, t), state=rng.normal(size=(n, 6)), force=rng.normal(size=(n, 3)) * 3,
                      point=rng.normal(size=(n, 3)), reward=rng.normal(size=n), q=rng.normal(size=n),
                      qd=rng.normal(size=n), link_pose=pose, success=rng.random(n) < 0.3, active=rng.random(n) < 0.9)


def record_synthetic(path: Path, lengths: list[list[int]], viewer_every: int = 1, seed: int = 0,
                     on_end=None, together: bool = False, writer_process: bool = False) -> dict[int, dict]:
    """Drive a recorder with len(lengths) instances, instance i running episodes of lengths[i] back to back
    (staggered across instances); returns the expected arrays and outcome of every episode by its index.
    `together`: the episodes that end in the same step are ended by one `end_episodes` call (as the env does);
    `writer_process`: write through the recorder's writer process (the env-driven tests and the crash test do)."""
    rng = np.random.default_rng(seed)
    n = len(lengths)
    queues = [list(ls) for ls in lengths]
    current: list[dict | None] = [None] * n
    expected: dict[int, dict] = {}
    next_index, step = 0, 0
    attachments = {"config.json": json.dumps({"seed": seed}).encode(), "objects/7179/mobility.urdf": b"<robot/>"}
    with McapRecorder(path, {"config": {"seed": seed}, "backend": "synthetic"}, attachments, viewer_every,
                      writer_process) as rec:
        while any(queues) or any(c is not None for c in current):
            for i in range(n):
                if current[i] is None and queues[i]:
                    meta = EpisodeMeta(next_index, seed, "synthetic", "synthetic 0", f"obj{i}", "cabinet", "prismatic")
                    current[i] = {"meta": meta, "length": queues[i].pop(0), "rows": []}
                    rec.begin_episode(i, meta)
                    next_index += 1
            rows = random_rows(rng, n, step * 0.05)
            rows.t += np.arange(n)  # per-instance clocks
            rec.log_step(rows)
            step += 1
            ended = []
            for i in reversed(range(n)):  # ends in a different order than the instances
                if current[i] is not None:
                    current[i]["rows"].append({k: np.array(getattr(rows, k)[i]) for k in FIELDS})
                    if len(current[i]["rows"]) == current[i]["length"]:
                        ended.append((i, current[i], bool(rng.random() < 0.5), float(rng.random())))
                        current[i] = None
            if together and ended:
                rec.end_episodes([i for i, *_ in ended], [ok for *_, ok, _ in ended], [x for *_, x in ended])
            for i, ep, success, chi in ended:
                if not together:
                    rec.end_episode(i, success, chi)
                expected[ep["meta"].index] = {
                    "meta": ep["meta"], "instance": i, "succeeded": success, "chi": chi,
                    **{k: np.stack([r[k] for r in ep["rows"]]) for k in FIELDS},
                }
                if on_end is not None:
                    on_end(ep["meta"].index)
    return expected


def assert_episode_equal(episode, want: dict) -> None:
    assert episode.meta == want["meta"]
    assert (episode.instance, episode.succeeded, episode.chi) == (want["instance"], want["succeeded"], want["chi"])
    for name in FIELDS:
        got = getattr(episode, name)
        assert got.shape == want[name].shape, name
        assert np.array_equal(got, want[name]), name
    assert episode.success.dtype == bool and episode.active.dtype == bool


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, dict[int, dict]]:
    path = tmp_path_factory.mktemp("rec") / "synthetic.mcap"
    # 3 instances, staggered; one episode of 600 steps forces the buffers to grow past their initial capacity.
    expected = record_synthetic(path, [[5, 600, 3], [40, 40, 1], [17, 2, 9, 30]], viewer_every=1)
    return path, expected


def test_episodes_ended_together_share_chunks_and_read_back_identical(tmp_path):
    from flexbench.recording.reader import McapFile
    from flexbench.recording.recover import recover

    path = tmp_path / "together.mcap"
    # all three instances end their first episodes at step 5 and their last ones at step 50, in one call each
    expected = record_synthetic(path, [[5, 45], [5, 300, 1], [5, 10, 35]], viewer_every=3, together=True)
    with McapEpisodes(path) as episodes:
        assert len(episodes) == len(expected) == 8
        for episode in episodes:
            assert_episode_equal(episode, expected[episode.meta.index])
    with McapFile(path) as file:
        step_chunks = [c for c in file.summary.chunk_indexes if 1 in c.message_index_offsets]
        assert len(step_chunks) < len(expected)  # ended together: one chunk per end_episodes call
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(path.read_bytes()[:-200])  # no summary, as after a kill
    report = recover(truncated, tmp_path / "recovered.mcap")
    assert sorted(report.kept) == sorted(expected) and not report.dropped
    with McapEpisodes(tmp_path / "recovered.mcap") as episodes:
        for episode in episodes:
            assert_episode_equal(episode, expected[episode.meta.index])


def test_end_episodes_rejects_unknown_and_repeated_instances(tmp_path):
    with McapRecorder(tmp_path / "x.mcap", {}) as rec:
        rec.begin_episode(0, EpisodeMeta(0, 0, "b", "v", "o", "c", "prismatic"))
        rec.log_step(random_rows(np.random.default_rng(0), 1, 0.0))
        with pytest.raises(ValueError, match="no episode is open on instance 3"):
            rec.end_episodes([0, 3], [True, True], [1.0, 1.0])
        with pytest.raises(ValueError, match="given twice"):
            rec.end_episodes([0, 0], [True, True], [1.0, 1.0])
        with pytest.raises(ValueError, match="1 instances, 2 successes"):
            rec.end_episodes([0], [True, False], [1.0])
        rec.end_episodes([0], [True], [1.0])  # nothing was lost by the refused calls
    with McapEpisodes(tmp_path / "x.mcap") as episodes:
        assert len(episodes) == 1 and len(episodes[0]) == 1


def test_synthetic_round_trip_reads_back_identical_arrays(synthetic):
    path, expected = synthetic
    with McapEpisodes(path) as episodes:
        assert len(episodes) == len(expected) == 10
        by_index = {e.meta.index: e for e in episodes}
        assert sorted(by_index) == sorted(expected)
        for index, want in expected.items():
            assert_episode_equal(by_index[index], want)
        assert episodes.run["backend"] == "synthetic"
        assert json.loads(episodes.run["config"]) == {"seed": 0}
        assert episodes.run["step_schema"] == "flexbench.Step v2"
        assert episodes[-1].meta == episodes[len(episodes) - 1].meta
        with pytest.raises(IndexError):
            episodes[len(episodes)]
    assert validate(path) == []


def test_random_access_decompresses_only_the_episode_chunk(tmp_path):
    path = tmp_path / "many.mcap"
    expected = record_synthetic(path, [[50] * 20], viewer_every=2)
    with McapEpisodes(path) as episodes:
        opened = episodes.file.bytes_read
        assert episodes.file.chunks_decompressed == 0
        assert_episode_equal(episodes[13], expected[13])
        assert episodes.file.chunks_decompressed == 1
        start = episodes.infos[13].start_time_ns
        chunk = next(c for c in episodes.file.summary.chunk_indexes if c.message_start_time == start)
        assert episodes.file.bytes_read - opened < 2 * chunk.chunk_length
        assert episodes.file.bytes_read < episodes.file.size / 5


def test_mcap_readers_and_protobuf_decoders_read_every_topic(synthetic):
    path, expected = synthetic
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics == {"/flexbench/step": "flexbench.Step", "/tf": "foxglove.FrameTransforms",
                          "/flexbench/force": "foxglove.SceneUpdate"}
        steps, tf, arrows, last_time = [], [], [], -1
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert message.log_time >= last_time
            last_time = message.log_time
            {"/flexbench/step": steps, "/tf": tf, "/flexbench/force": arrows}[channel.topic].append((message, decoded))
        assert {m.name for m in reader.iter_metadata()} == {"flexbench.run", "flexbench.episode"}
        assert {a.name for a in reader.iter_attachments()} == {"config.json", "objects/7179/mobility.urdf"}
    total = sum(len(e["t"]) for e in expected.values())
    assert len(steps) == len(tf) == len(arrows) == total
    for message, step in steps:
        want = expected[step.episode]
        k = step.step
        assert step.instance == want["instance"] and step.t == want["t"][k]
        assert list(step.state) == list(want["state"][k]) and list(step.link_pose) == list(want["link_pose"][k])
        assert (step.success, step.active) == (want["success"][k], want["active"][k])
        assert message.publish_time == message.log_time
    for (message, transforms), (_, step) in zip(tf, steps):
        frame = transforms.transforms[0]
        assert frame.timestamp.seconds * 10**9 + frame.timestamp.nanos == message.log_time
        pose = expected[step.episode]["link_pose"][step.step]
        got = [frame.translation.x, frame.translation.y, frame.translation.z,
               frame.rotation.w, frame.rotation.x, frame.rotation.y, frame.rotation.z]
        assert np.allclose(got, pose) and (frame.parent_frame_id, frame.child_frame_id) == ("episode", "target_link")
    for (message, scene), (_, step) in zip(arrows, steps):
        arrow = scene.entities[0].arrows[0]
        q = arrow.pose.orientation
        length = arrow.shaft_length + arrow.head_length
        force = quat_rotate(np.array([q.w, q.x, q.y, q.z]), np.array([1.0, 0, 0])) * length / ARROW_M_PER_N
        assert np.allclose(force, expected[step.episode]["force"][step.step])
        p = arrow.pose.position
        assert np.allclose([p.x, p.y, p.z], expected[step.episode]["point"][step.step])
        # viewer_every 1: each arrow lives one control step (the synthetic clock: 0.05 s), so none outlasts its
        # episode; a one-row episode's arrow lives 1 ns (0 would mean forever)
        lifetime = scene.entities[0].lifetime
        step_ns = round(0.05 * 1e9) if len(expected[step.episode]["t"]) > 1 else 1
        assert lifetime.seconds * 10**9 + lifetime.nanos == step_ns and scene.entities[0].frame_id == "episode"


def test_timeline_is_wall_clock_with_monotonic_sequences(tmp_path):
    """log_time starts at the recording's wall-clock start; sequence and publish_time grow on every channel across
    episodes; each force arrow lives until the next one (viewer_every steps)."""
    import time

    before = time.time_ns()
    path = tmp_path / "timeline.mcap"
    record_synthetic(path, [[7, 9], [5, 12, 3]], viewer_every=2, together=True)
    after = time.time_ns()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        last: dict[str, tuple[int, int]] = {}
        messages = 0
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert message.publish_time == message.log_time >= before
            if channel.topic in last:
                assert message.sequence == last[channel.topic][0] + 1, channel.topic
                assert message.log_time > last[channel.topic][1], channel.topic
            else:
                assert message.sequence == 0 and message.log_time <= after
            last[channel.topic] = (message.sequence, message.log_time)
            if channel.topic == "/flexbench/force":
                lifetime = decoded.entities[0].lifetime
                assert lifetime.seconds * 10**9 + lifetime.nanos == 2 * round(0.05 * 1e9)
            messages += 1
    assert set(last) == {"/flexbench/step", "/tf", "/flexbench/force"} and messages > 40


def test_step_messages_decode_with_a_generic_protobuf_class(synthetic):
    path, expected = synthetic
    Step = step_message_class()
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/flexbench/step"]):
            assert len(message.data) == STEP_SIZE
            step = Step.FromString(message.data)
            assert list(step.force) == list(expected[step.episode]["force"][step.step])


def test_episodes_are_monotonic_and_separate_in_log_time(synthetic):
    path, _ = synthetic
    with McapEpisodes(path) as episodes:
        infos = episodes.infos
        for before, after in zip(infos, infos[1:]):
            assert after.start_time_ns > before.end_time_ns
        for info, episode in zip(infos, episodes):
            assert info.length == len(episode)
            assert info.end_time_ns - info.start_time_ns == round((episode.t[-1] - episode.t[0]) * 1e9)


def test_a_killed_file_streams_every_flushed_episode(tmp_path):
    """A writer that never finishes leaves what it flushed readable straight through (as measured for mcap 1.6).
    Step messages are flushed at every episode end, viewer messages in batches; recover rebuilds the latter."""
    from flexbench.recording.recover import recover

    path = tmp_path / "open.mcap"
    rec = McapRecorder(path, {}, viewer_every=1)
    rng = np.random.default_rng(1)
    for e in range(3):
        rec.begin_episode(0, EpisodeMeta(e, 0, "b", "v", "o", "c", "prismatic"))
        for k in range(10):
            rec.log_step(random_rows(rng, 1, k * 0.05))
        rec.end_episode(0, True, 1.0)
    rec.sync()  # the writer process has written every ended episode
    messages = []
    with open(path, "rb") as f:  # no close(): the file has no summary, as after a kill
        with pytest.raises(EndOfFile):  # mcap's streaming reader stops at the missing footer
            for item in NonSeekingReader(f).iter_messages(log_time_order=False):
                messages.append(item)
    assert [channel.topic for _, channel, _ in messages] == ["/flexbench/step"] * 30
    report = recover(path, tmp_path / "good.mcap")
    assert report.kept == [0, 1, 2] and validate(tmp_path / "good.mcap") == []
    rec.close()
    with open(path, "rb") as f:
        assert len(list(make_reader(f).iter_messages())) == 3 * 10 * 3


def test_recover_rebuilds_the_viewer_messages_the_recorder_wrote(synthetic, tmp_path):
    from flexbench.recording.recover import recover

    path, expected = synthetic
    report = recover(path, tmp_path / "copy.mcap")
    assert sorted(report.kept) == sorted(expected)
    decoded = {}
    for name in (path, tmp_path / "copy.mcap"):
        with open(name, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            decoded[name] = sorted(((c.topic, m.log_time, m.publish_time, m.sequence, d.SerializeToString())
                                    for _, c, m, d in reader.iter_decoded_messages()), key=lambda x: x[:2])
    original, rebuilt = decoded.values()
    assert len(original) == len(rebuilt)
    assert original == rebuilt


def test_viewer_every_thins_the_viewer_topics(tmp_path):
    path = tmp_path / "thin.mcap"
    expected = record_synthetic(path, [[23, 7]], viewer_every=5)
    with open(path, "rb") as f:
        reader = make_reader(f)
        counts = reader.get_summary().statistics.channel_message_counts
        topics = {c.id: c.topic for c in reader.get_summary().channels.values()}
    by_topic = {topics[i]: n for i, n in counts.items()}
    assert by_topic == {"/flexbench/step": 30, "/tf": math.ceil(23 / 5) + math.ceil(7 / 5),
                        "/flexbench/force": math.ceil(23 / 5) + math.ceil(7 / 5)}
    off = tmp_path / "off.mcap"
    record_synthetic(off, [[4]], viewer_every=0)
    with McapEpisodes(off) as episodes:
        assert {c.topic for c in episodes.file.summary.channels.values()} == {"/flexbench/step"}
        assert len(episodes[0]) == 4
    assert validate(path) == [] and validate(off) == []
    assert len(expected) == 2


def test_rows_without_an_open_episode_are_ignored_and_bad_shapes_rejected(tmp_path):
    rng = np.random.default_rng(2)
    with McapRecorder(tmp_path / "x.mcap", {}) as rec:
        rec.log_step(random_rows(rng, 4, 0.0))  # nothing open yet
        rec.begin_episode(2, EpisodeMeta(0, 0, "b", "v", "o", "c", "revolute"))
        kept = random_rows(rng, 4, 0.05)
        rec.log_step(kept)
        state = kept.state
        kept.state = state[:, :5]  # the same StepRecord again, one array swapped for a bad one (checked again)
        with pytest.raises(ValueError, match="state"):
            rec.log_step(kept)
        kept.state = state
        bad = random_rows(rng, 4, 0.1)
        bad.state = bad.state[:, :5]
        with pytest.raises(ValueError, match="state"):
            rec.log_step(bad)
        with pytest.raises(ValueError, match="instance 2"):
            rec.log_step(random_rows(rng, 2, 0.1))
        with pytest.raises(ValueError, match="no episode is open on instance 1"):
            rec.end_episode(1, False, 0.0)
        rec.end_episode(2, False, 0.25)
    with McapEpisodes(tmp_path / "x.mcap") as episodes:
        assert len(episodes) == 1 and len(episodes[0]) == 1
        assert np.array_equal(episodes[0].state[0], kept.state[2])


def test_info_and_validate_commands(synthetic, tmp_path):
    path, _ = synthetic
    runner = CliRunner()
    result = runner.invoke(app, ["dataset", "info", str(path)])
    assert result.exit_code == 0, result.output
    assert "10 episodes" in result.output and "flexbench.Step" in result.output and "config.json" in result.output
    result = runner.invoke(app, ["dataset", "validate", str(path)])
    assert result.exit_code == 0 and "valid" in result.output


class CapturingRecorder(McapRecorder):
    """A recorder that also keeps what the env handed it, to compare with what the file gives back."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.open: dict[int, dict] = {}
        self.done: dict[int, dict] = {}

    def begin_episode(self, instance, meta) -> None:
        super().begin_episode(instance, meta)
        self.open[instance] = {"meta": meta, "instance": instance, "rows": []}

    def log_step(self, rows) -> None:
        super().log_step(rows)
        for instance, ep in self.open.items():
            ep["rows"].append({k: np.array(getattr(rows, k)[instance]) for k in FIELDS})

    def log_initial(self, instances, rows) -> None:
        super().log_initial(instances, rows)
        for i in np.asarray(instances).tolist():
            self.open[i]["rows"].append({**{k: np.array(getattr(rows, k)[i]) for k in FIELDS}, "t": np.array(0.0),
                                         "force": np.zeros(3), "reward": np.array(0.0), "success": np.array(False),
                                         "active": np.array(True)})

    def end_episodes(self, instances, success, chi) -> None:
        super().end_episodes(instances, success, chi)
        for instance, ok, x in zip(instances, success, chi):
            ep = self.open.pop(int(instance))
            self.done[ep["meta"].index] = {"meta": ep["meta"], "instance": int(instance), "succeeded": bool(ok),
                                           "chi": float(x), **{k: np.stack([r[k] for r in ep["rows"]]) for k in FIELDS}}


@pytest.fixture(scope="module")
def test_objects():
    from flexbench.objects.splits import load_split_objects

    return load_split_objects("default", "test")


@pytest.mark.parametrize("backend", ["mujoco", "sapien", "pybullet"])
def test_real_episodes_round_trip_on_every_backend(backend, test_objects, tmp_path):
    from flexbench.envs.force_space import EnvConfig, ForceSpaceEnv
    from flexbench.learn.policy import AnalyticPolicy

    path = tmp_path / f"{backend}.mcap"
    recorder = CapturingRecorder(path, {"backend": backend})
    try:
        for joint in ("prismatic", "revolute"):
            objects = [o for o in test_objects if o.joint_type == joint][:2]
            env = ForceSpaceEnv(objects, EnvConfig(joint=joint, num_envs=3, episode_steps=40, frame="world"),
                                backend, seed=1)
            try:
                env.recorder = recorder
                env.episodes_started = len(recorder.done) + len(recorder.open)
                env.reset(seed=1)
                policy = AnalyticPolicy(joint, env.config.max_force)
                while env.running.any():
                    env.step(policy.act(env.world_state))
            finally:
                env.close()
    finally:
        recorder.close()
    assert len(recorder.done) == 6 and validate(path) == []
    with McapEpisodes(path) as episodes:
        assert len(episodes) == 6
        for episode in episodes:
            want = recorder.done[episode.meta.index]
            assert_episode_equal(episode, want)
            assert episode.meta.backend == backend and episode.meta.sim_version.startswith(backend)
            # the analytic planner opens every joint: success, q rising, the force along the opening direction
            assert episode.succeeded and episode.success[-1] and episode.chi > 0.9
            # row 0 is the state before any force; every later row carries the force applied in that step
            assert np.all(episode.force[0] == 0.0) and episode.reward[0] == 0.0 and episode.t[0] == 0.0
            assert episode.q[-1] > episode.q[0] and np.allclose(np.linalg.norm(episode.force[1:], axis=1), 5.0)
            assert np.allclose(episode.force[1], AnalyticPolicy(episode.meta.joint_type, 5.0).act(episode.state[:1])[0])


@pytest.mark.parametrize("backend", ["mujoco", "sapien", "pybullet"])
def test_record_command_on_every_backend(backend, tmp_path):
    path = tmp_path / "rec.mcap"
    result = CliRunner().invoke(app, ["record", "--backend", backend, "--policy", "random", "--episodes", "4",
                                      "--episode-steps", "15", "--num-envs", "2", "--seed", "3", "--out", str(path)])
    assert result.exit_code == 0, result.output
    assert validate(path) == []
    with McapEpisodes(path) as episodes:
        assert len(episodes) == 4 and sorted(i.meta.index for i in episodes.infos) == [0, 1, 2, 3]
        assert {i.meta.joint_type for i in episodes.infos} == {"prismatic", "revolute"}
        assert all(i.meta.backend == backend and i.length <= 15 + 1 for i in episodes.infos)  # + the initial row
        assert episodes.run["policy"] == "random" and json.loads(episodes.run["config"])["record"]["seed"] == 3
        names = {a.name for a in episodes.file.summary.attachment_indexes}
        assert "config.json" in names and sum(n.endswith("mobility.urdf") for n in names) == 13
        forces = np.concatenate([e.force for e in episodes])
        assert (np.linalg.norm(forces, axis=1) <= 5.0 + 1e-9).all() and forces.std() > 0.5
        applied = np.linalg.norm(forces, axis=1) > 0  # row 0 of each episode is the state before any force
        assert np.allclose(np.linalg.norm(forces[applied], axis=1), 5.0)  # `random` is eval's full-force baseline


def test_record_command_with_a_trained_policy_folder(tmp_path):
    """`--policy RUN` loads the run folder's network; row k's force is the policy's answer to row k-1's state."""
    import torch

    from flexbench.learn.policy import TwoHeadActor, load_policy, save_policy

    run = tmp_path / "run"
    run.mkdir()
    torch.manual_seed(0)
    save_policy(run, TwoHeadActor(6, (16, 16), 5.0))
    card = {"env": {"joint": "revolute", "frame": "axis", "max_force": 5.0},
            "network": {"kind": "two-head", "hidden": [16, 16]}}
    (run / "run_card.json").write_text(json.dumps(card))
    path = tmp_path / "policy.mcap"
    result = CliRunner().invoke(app, ["record", "--policy", str(run), "--episodes", "3", "--episode-steps", "12",
                                      "--num-envs", "2", "--viewer-every", "3", "--out", str(path)])
    assert result.exit_code == 0, result.output
    policy = load_policy(run)
    with McapEpisodes(path) as episodes:
        assert len(episodes) == 3 and {i.meta.joint_type for i in episodes.infos} == {"revolute"}
        for episode in episodes:
            assert np.allclose(episode.force[1:], policy.act(episode.state[:-1]))
    assert validate(path) == []
    bad = CliRunner().invoke(app, ["record", "--policy", str(tmp_path), "--out", str(tmp_path / "x.mcap")])
    assert bad.exit_code == 2 and "not a training run folder" in bad.output
    assert not (tmp_path / "x.mcap").exists()


def test_file_structure_follows_the_mcap_spec(synthetic):
    """flexbench writes MCAP itself: check the footer CRC, chunk indexes and message indexes byte by byte."""
    import struct
    import zlib

    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.records import MessageIndex

    path, _ = synthetic
    data = path.read_bytes()
    assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"
    footer = len(data) - 8 - 29
    opcode, length, summary_start, summary_offset_start, crc = struct.unpack_from("<BQQQI", data, footer)
    assert (opcode, length) == (0x02, 20)
    assert crc == zlib.crc32(data[summary_start : footer + 1 + 8 + 16])
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    for index in summary.chunk_indexes:
        start = index.chunk_start_offset
        opcode, length = struct.unpack_from("<BQ", data, start)
        assert opcode == 0x06 and 9 + length == index.chunk_length
        begin, end, size, chunk_crc = struct.unpack_from("<QQQI", data, start + 9)
        assert (begin, end, size) == (index.message_start_time, index.message_end_time, index.uncompressed_size)
        compressed = data[start + index.chunk_length - index.compressed_size : start + index.chunk_length]
        payload = zstandard.ZstdDecompressor().decompress(compressed, max_output_size=size)
        assert len(payload) == size and zlib.crc32(payload) == chunk_crc
        first_index = start + index.chunk_length
        assert min(index.message_index_offsets.values()) == first_index
        total = 0
        for channel_id, offset in index.message_index_offsets.items():
            opcode, length = struct.unpack_from("<BQ", data, offset)
            assert opcode == 0x07
            entries = MessageIndex.read(ReadDataStream(io.BytesIO(data[offset + 9 : offset + 9 + length])))
            assert entries.channel_id == channel_id
            for log_time, at in entries.records:
                op, _, channel, _, log = struct.unpack_from("<BQHIQ", payload, at)
                assert (op, channel, log) == (0x05, channel_id, log_time)
            total += 9 + length
        assert total == index.message_index_length


def test_a_dead_writer_process_is_an_error_naming_the_file(tmp_path):
    """The writer process dying (here: killed) makes the next hand-over fail with one line naming the file."""
    rec = McapRecorder(tmp_path / "w.mcap", {}, viewer_every=0)
    rec._file._child.kill()
    rec._file._child.wait()
    rec.begin_episode(0, EpisodeMeta(0, 0, "b", "v", "o", "c", "prismatic"))
    rec.log_step(random_rows(np.random.default_rng(0), 1, 0.0))
    with pytest.raises(OSError, match="w.mcap: the recording's writer process ended"):
        rec.end_episode(0, True, 1.0)
    with pytest.raises(OSError, match="w.mcap"):
        rec.close()
    with pytest.raises(OSError, match="missing"):
        McapRecorder(tmp_path / "missing" / "x.mcap", {})


def test_torch_dataset_gives_every_transition(synthetic):
    """McapStepDataset: (state of row k-1, force of row k, reward of row k, state of row k) for every k >= 1."""
    from flexbench.episodes import McapStepDataset

    path, _ = synthetic
    with McapEpisodes(path) as episodes:
        loaded = [e for e in episodes if len(e) >= 2]
        data = McapStepDataset(episodes)
    assert len(data) == sum(len(e) - 1 for e in loaded)
    first = loaded[0]
    assert np.allclose(data[0]["state"].numpy(), first.state[0])
    assert np.allclose(data[0]["action"].numpy(), first.force[1])
    assert np.allclose(data[0]["next_state"].numpy(), first.state[1]) and data[len(first) - 2]["done"] == 1.0
