"""McapRecorder: batched episodes of the force-space env into one crash-safe MCAP file.

Steps are buffered per instance in preallocated arrays that already have the byte layout of their MCAP records
(`flexbench.recording.schema.step_record_layout`; capacity doubles when full, no per-step Python objects).
`end_episode` fills in the per-episode fields, writes the whole episode as zstd chunk(s) followed by its Metadata
record and flushes, so a process killed at any point loses only episodes that had not ended.

File layout (all documented choices):
- `/flexbench/step`, `flexbench.Step` v1 (see `flexbench.recording.schema`): one message per row. The env logs
  row 0 of every episode with `log_initial` (the state before any force: t 0, zero force and reward), then one
  row per control step, so an episode of T control steps has T + 1 rows and every force has its state.
- `/tf` (`foxglove.FrameTransforms`) and `/flexbench/force` (`foxglove.SceneUpdate` arrow) every `viewer_every`-th
  step of each episode (steps 0, k, 2k, ...; default VIEWER_EVERY = 4, i.e. 5 Hz; 0 turns them off); see `flexbench.recording.viewer`. They are derived
  data: the recorder encodes them `VIEWER_BATCH_STEPS` steps at a time (several episodes per chunk), after the
  episodes' own chunks, so their per-episode cost is shared; after a kill, `recover` rebuilds the missing ones
  from the step records.
- log_time (ns) = the episode's offset + (t - t of its first step) in simulated ns (never before the offset).
  Episodes are written one after another on a single file clock: each starts `EPISODE_GAP_NS` after the previous
  one's last message, so times are monotonic within a file and episodes never overlap. publish_time = the env's
  own t in ns.
- Metadata `flexbench.run` once (versions, git commit, viewer_every, the caller's run_meta: strings as they are,
  anything else as JSON), then one `flexbench.episode` per episode (EpisodeMeta fields, instance, success, chi,
  length, start_time_ns, end_time_ns): a surviving episode record means the episode's chunks were written before
  it. Attachments (resolved config, URDFs) follow the run record.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from flexbench.recording.schema import (
    EPISODE_METADATA,
    RUN_METADATA,
    SCHEMA_VERSION_KEY,
    STEP_SCHEMA_NAME,
    STEP_SCHEMA_VERSION,
    STEP_TOPIC,
    step_file_descriptor_set,
    step_record_layout,
)
from flexbench.recording.viewer import viewer_blocks, viewer_schemas
from flexbench.recording.writer import McapWriter, MessageBlock

EPISODE_GAP_NS = 1_000_000_000
CHUNK_TARGET_BYTES = 4 * 2**20
VIEWER_BATCH_STEPS = 4096  # viewer messages are written for this many steps at a time
# Default viewer rate: /tf and force arrows every 4th control step (5 Hz of the 20 Hz control). Encoding them every
# step costs ~4.5x the rest of the recorder (measured by benchmarks/recording.py: 5.8 vs 1.3 us per step), which
# would break the 10 % recording budget on MuJoCo; the full per-step record on /flexbench/step is always 20 Hz.
VIEWER_EVERY = 4
_VIEWER_FIELDS = ("log_time", "publish_time", "step", "link_pose", "force", "point")
_INITIAL_CAPACITY = 256
_RECORDING_LIBRARIES = ("mcap", "foxglove-schemas-protobuf", "protobuf", "zstandard", "pyarrow")
_MEDIA_TYPES = {".urdf": "application/xml", ".xml": "application/xml", ".json": "application/json",
                ".yaml": "application/yaml", ".yml": "application/yaml", ".txt": "text/plain"}


@dataclass(frozen=True)
class EpisodeMeta:
    """What identifies an episode: written to its Metadata record and returned by the reader."""

    index: int
    seed: int
    backend: str
    sim_version: str
    object_id: str
    category: str
    joint_type: str


def run_metadata(run_meta: dict[str, Any], viewer_every: int) -> dict[str, str]:
    """The `flexbench.run` record: versions and git commit (flexbench.learn.run.versions plus the recording
    libraries), the step schema, then the caller's fields (non-strings as JSON)."""
    from flexbench.learn.run import versions

    out = {f"{name}_version" if name != "git_commit" else name: value for name, value in versions().items()}
    for name in _RECORDING_LIBRARIES:
        try:
            out[f"{name}_version"] = version(name)
        except PackageNotFoundError:
            out[f"{name}_version"] = "not installed"
    out.update(step_schema=f"{STEP_SCHEMA_NAME} v{STEP_SCHEMA_VERSION}", viewer_every=str(viewer_every))
    for key, value in run_meta.items():
        out[str(key)] = value if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)
    return out


class McapRecorder:
    """Record batched force-space episodes to `path` (see the module docstring for the file layout).

    Call `log_step` once per control step with every instance's row; rows whose instance has no open episode are
    ignored. `end_episode` writes and flushes the episode. Use as a context manager or call `close()` in a finally.
    """

    def __init__(self, path: str | Path, run_meta: dict, attachments: dict[str, bytes] | None = None,
                 viewer_every: int = VIEWER_EVERY) -> None:
        if viewer_every < 0:
            raise ValueError(f"viewer_every must be >= 0 (0: no viewer topics), got {viewer_every}")
        self.path = Path(path)
        self.viewer_every = viewer_every
        self._file = open(self.path, "wb")
        self._writer = McapWriter(self._file)
        step_schema = self._writer.add_schema(STEP_SCHEMA_NAME, "protobuf", step_file_descriptor_set())
        self._step_channel = self._writer.add_channel(STEP_TOPIC, "protobuf", step_schema,
                                                      {SCHEMA_VERSION_KEY: STEP_SCHEMA_VERSION})
        self._viewer_channels: dict[str, int] = {}
        if viewer_every:
            for topic, (name, data) in viewer_schemas().items():
                schema_id = self._writer.add_schema(name, "protobuf", data)
                self._viewer_channels[topic] = self._writer.add_channel(topic, "protobuf", schema_id)
        self._writer.add_metadata(RUN_METADATA, run_metadata(run_meta, viewer_every))
        for name, data in (attachments or {}).items():
            self._writer.add_attachment(name, _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream"),
                                        bytes(data))
        self._writer.flush()
        self._open: dict[int, EpisodeMeta] = {}  # the open episode of each instance
        self._layout = step_record_layout(self._step_channel)
        self._set_buffer(self._blank(0, _INITIAL_CAPACITY))  # (instances, capacity) step records
        self._length = np.zeros(0, dtype=np.int64)
        self._rows = self._blank(0)
        self._open_ids = np.zeros(0, dtype=np.int64)
        self._longest = 0  # upper bound on the length of any open episode
        self._next_start_ns = 0
        self._viewer_pending: list[tuple[np.ndarray, ...]] = []  # viewer inputs of episodes not yet shown
        self._viewer_pending_steps = 0
        self._closed = False
        self.episodes_written = 0

    # ---- episodes ------------------------------------------------------------------------------------------
    def begin_episode(self, instance: int, meta: EpisodeMeta) -> None:
        """Open an episode on row `instance`; an episode still open there is discarded (it never ended)."""
        if self._closed:
            raise ValueError(f"{self.path}: recorder is closed")
        if instance < 0:
            raise ValueError(f"instance must be >= 0, got {instance}")
        if not 0 <= meta.index < 2**32:
            raise ValueError(f"EpisodeMeta.index must be in [0, 2**32), got {meta.index}")
        self._grow_instances(instance + 1)
        self._open[instance] = meta
        self._length[instance] = 0
        self._open_ids = np.array(sorted(self._open), dtype=np.int64)

    def log_step(self, t: float | np.ndarray, state: np.ndarray, force: np.ndarray, point: np.ndarray,
                 reward: np.ndarray, q: np.ndarray, qd: np.ndarray, link_pose: np.ndarray, success: np.ndarray,
                 active: np.ndarray) -> None:
        """Append one control step for every instance with an open episode (arrays have a leading instance axis).

        Row k of an episode is control step k as the env reports it once the step is done: the `force` (N) it
        applied during the step, and the `state`, `point` (m), `reward`, `q`, `qd`, `link_pose`, `success` and
        `active` it read afterwards, at simulated time `t` (s; one float, or one per instance). The rows are
        copied into the recorder's buffers: views into the env's own buffers are fine."""
        if not self._open:
            return
        n = len(state)
        shapes = (state.shape, force.shape, point.shape, reward.shape, q.shape, qd.shape, link_pose.shape,
                  success.shape, active.shape)
        if shapes != ((n, 6), (n, 3), (n, 3), (n,), (n,), (n,), (n, 7), (n,), (n,)):
            raise ValueError(f"log_step expects state (N,6), force (N,3), point (N,3), reward/q/qd/success/active "
                             f"(N,), link_pose (N,7); got {shapes}")
        if self._open_ids[-1] >= n:
            raise ValueError(f"episode open on instance {int(self._open_ids[-1])} but log_step got {n} rows")
        self._append(self._open_ids, t, state, force, point, reward, q, qd, link_pose, success, active)

    def log_initial(self, instances: np.ndarray, state: np.ndarray, point: np.ndarray, q: np.ndarray,
                    qd: np.ndarray, link_pose: np.ndarray) -> None:
        """Row 0 of the episodes just begun on `instances` (full (N, ...) arrays, as for log_step): the state
        before any force, at t = 0 with zero force and reward, so the first applied force has the state it
        answered. Episodes whose row 0 is logged have T + 1 rows for T control steps."""
        ids = np.asarray(instances, dtype=np.int64)
        missing = [int(i) for i in ids if int(i) not in self._open or self._length[i] != 0]
        if missing:
            raise ValueError(f"log_initial needs freshly begun episodes; instance(s) {missing} have none")
        n = len(state)
        zeros = np.zeros(n)
        self._append(ids, 0.0, state, np.zeros((n, 3)), point, zeros, q, qd, link_pose, zeros.astype(bool),
                     np.ones(n, dtype=bool))

    def _append(self, ids: np.ndarray, t: float | np.ndarray, state: np.ndarray, force: np.ndarray,
                point: np.ndarray, reward: np.ndarray, q: np.ndarray, qd: np.ndarray, link_pose: np.ndarray,
                success: np.ndarray, active: np.ndarray) -> None:
        """Append rows `ids` of the given (N, ...) arrays to the episodes open on those instances."""
        n = len(state)
        if len(self._rows) != n:
            self._rows = self._blank(n)
        if self._longest >= self._buffer.shape[1]:
            self._grow_capacity()
        rows = self._rows
        rows["t"] = t
        rows["state"] = state
        rows["force"] = force
        rows["point"] = point
        rows["reward"] = reward
        rows["q"] = q
        rows["qd"] = qd
        rows["link_pose"] = link_pose
        rows["success"] = success
        rows["active"] = active
        at = self._length[ids]
        # copied as raw bytes: numpy copies records of a packed dtype one field at a time
        self._buffer_bytes[ids, at] = rows.view(np.uint8).reshape(n, rows.itemsize)[ids]
        self._length[ids] = at + 1
        self._longest += 1

    def end_episode(self, instance: int, success: bool, chi: float) -> None:
        """Write the episode open on `instance` (its steps, viewer messages, Metadata record) and flush."""
        meta = self._open.pop(instance, None)
        if meta is None:
            raise ValueError(f"no episode is open on instance {instance}")
        self._open_ids = np.array(sorted(self._open), dtype=np.int64)
        records = self._buffer[instance, : self._length[instance]]
        start_ns = self._next_start_ns
        if len(records):
            index = np.arange(len(records))
            t = np.ascontiguousarray(records["t"])
            log_ns = (start_ns + np.round(np.maximum(t - t[0], 0.0) * 1e9)).astype(np.uint64)
            records["episode"], records["instance"] = meta.index, instance
            records["step"], records["sequence"] = index, index
            records["log_time"], records["publish_time"] = log_ns, np.round(t * 1e9).clip(0).astype(np.uint64)
            per_chunk = max(1, CHUNK_TARGET_BYTES // self._layout.size)
            for lo in range(0, len(records), per_chunk):
                chunk = records[lo : lo + per_chunk]
                lengths = np.full(len(chunk), chunk.itemsize)
                self._writer.add_chunk([MessageBlock(self._step_channel, np.ascontiguousarray(chunk["log_time"]),
                                                     chunk.tobytes(), lengths)])
            end_ns = int(log_ns.max())
        else:
            end_ns = start_ns
        self._next_start_ns = end_ns + EPISODE_GAP_NS
        record = {f.name: str(getattr(meta, f.name)) for f in fields(meta)}
        record.update(instance=str(instance), success=str(bool(success)).lower(), chi=repr(float(chi)),
                      length=str(len(records)), start_time_ns=str(start_ns), end_time_ns=str(end_ns))
        self._writer.add_metadata(EPISODE_METADATA, record)
        self._writer.flush()
        self.episodes_written += 1
        if not self._open:
            self._longest = 0
        if self.viewer_every and len(records):
            shown = slice(None, None, self.viewer_every)  # steps 0, k, 2k, ...
            # aligned copies: numpy works far slower on the packed record fields than on plain arrays
            self._viewer_pending.append(tuple(np.ascontiguousarray(records[f][shown]) for f in _VIEWER_FIELDS))
            self._viewer_pending_steps += len(self._viewer_pending[-1][0])
            if self._viewer_pending_steps >= VIEWER_BATCH_STEPS:
                self._write_viewer()

    def _write_viewer(self) -> None:
        """Encode and write the viewer messages of every episode ended since the last batch."""
        if not self._viewer_pending:
            return
        columns = [np.concatenate(parts) for parts in zip(*self._viewer_pending)]
        self._viewer_pending, self._viewer_pending_steps = [], 0
        for lo in range(0, len(columns[0]), VIEWER_BATCH_STEPS):
            self._writer.add_chunk(viewer_blocks(self._viewer_channels, *(c[lo : lo + VIEWER_BATCH_STEPS]
                                                                         for c in columns)))
        self._writer.flush()

    # ---- buffers -------------------------------------------------------------------------------------------
    def _blank(self, *shape: int) -> np.ndarray:
        """Step records of `shape`, every constant byte (keys, lengths) in place."""
        return self._layout.template(int(np.prod(shape))).reshape(shape)

    def _grow_instances(self, n: int) -> None:
        if n <= len(self._buffer):
            return
        old = self._buffer_bytes
        self._set_buffer(self._blank(max(n, 2 * len(old)), old.shape[1]))
        self._buffer_bytes[: len(old)] = old
        length = np.zeros(len(self._buffer), dtype=np.int64)
        length[: len(self._length)] = self._length
        self._length = length

    def _grow_capacity(self) -> None:
        self._longest = int(self._length[self._open_ids].max()) if self._open else 0
        if self._longest < self._buffer.shape[1]:
            return
        old = self._buffer_bytes
        self._set_buffer(self._blank(len(old), 2 * old.shape[1]))
        self._buffer_bytes[:, : old.shape[1]] = old

    def _set_buffer(self, buffer: np.ndarray) -> None:
        self._buffer = buffer
        self._buffer_bytes = buffer.view(np.uint8).reshape(*buffer.shape, buffer.itemsize)

    # ---- file ----------------------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file (summary and index); episodes still open are discarded. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._open.clear()
        try:
            self._write_viewer()
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
