"""The writing half of a recording: episodes' step records in, a crash-safe MCAP file out.

`EpisodeFile` takes the raw step records of episodes that ended together (built by `McapRecorder`'s staging),
lays them on the file clock, writes them as zstd chunk(s) followed by one Metadata record each, flushes, and
encodes the viewer topics in batches. It runs inside the recording process, or in a writer process
(`flexbench.recording.writer_process`) so that encoding and compression leave the simulator's process.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from flexbench.records import EpisodeMeta
from flexbench.recording.layout import format_episode_info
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
from flexbench.recording.viewer import arrow_lifetime_ns, viewer_blocks, viewer_schemas
from flexbench.recording.writer import McapWriter, MessageBlock

EPISODE_GAP_NS = 1_000_000_000
CHUNK_TARGET_BYTES = 4 * 2**20
VIEWER_BATCH_STEPS = 1024  # viewer messages are encoded and written for this many shown steps at a time
STEP_CHANNEL_ID = 1  # the step channel is the file's first: the staging builds its records for this id
_VIEWER_FIELDS = ("log_time", "link_pose", "force", "point")
_MEDIA_TYPES = {".urdf": "application/xml", ".xml": "application/xml", ".json": "application/json",
                ".yaml": "application/yaml", ".yml": "application/yaml", ".txt": "text/plain"}


class EpisodeFile:
    """One recording file being written: header, schemas, channels, the run record and attachments at
    construction, then `write_episodes` per batch of ended episodes, `close()` for the summary."""

    def __init__(self, path: str | Path, run_record: dict[str, str], attachments: dict[str, bytes],
                 viewer_every: int) -> None:
        self.path = Path(path)
        self.viewer_every = viewer_every
        self._file = open(self.path, "wb")
        self._writer = McapWriter(self._file)
        step_schema = self._writer.add_schema(STEP_SCHEMA_NAME, "protobuf", step_file_descriptor_set())
        self._step_channel = self._writer.add_channel(STEP_TOPIC, "protobuf", step_schema,
                                                      {SCHEMA_VERSION_KEY: STEP_SCHEMA_VERSION}, STEP_CHANNEL_ID)
        self._viewer_channels: dict[str, int] = {}
        if viewer_every:
            for topic, (name, data) in viewer_schemas().items():
                schema_id = self._writer.add_schema(name, "protobuf", data)
                self._viewer_channels[topic] = self._writer.add_channel(topic, "protobuf", schema_id)
        self._writer.add_metadata(RUN_METADATA, run_record)
        for name, data in attachments.items():
            self._writer.add_attachment(name, _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream"),
                                        bytes(data))
        self._writer.flush()
        self._layout = step_record_layout(self._step_channel)
        self._range = np.zeros(0, dtype=np.uint32)
        self._next_start_ns = time.time_ns()  # the file clock starts at the wall-clock time of the recording
        self._step_sequence = 0  # step messages written so far (the channel's sequence)
        self._viewer_sequence = 0
        self._viewer_pending: list[np.ndarray] = []  # the shown step records (raw bytes) of episodes not yet shown
        self._viewer_lifetimes: list[np.ndarray] = []  # the arrow lifetime (ns) of each pending shown step
        self._viewer_pending_steps = 0

    def write_episodes(self, data: np.ndarray, metas: list[EpisodeMeta], ids: list[int], success: list[bool],
                       chi: list[float], lengths: list[int]) -> None:
        """Write consecutive episodes' step records (`data`: their raw bytes, one uint8 row per record, `lengths[k]`
        records each, per-episode fields still unset) as shared chunk(s), then one Metadata record each, and
        flush. The records are filled in place: `data` must be the caller's to change."""
        records = np.ascontiguousarray(data).reshape(-1).view(self._layout.dtype)
        times, lifetimes = self._write_steps(records, lengths, metas, ids)
        for meta, instance, ok, x, length, (start_ns, end_ns) in zip(metas, ids, success, chi, lengths, times):
            self._writer.add_metadata(EPISODE_METADATA,
                                      format_episode_info(meta, instance, ok, x, length, start_ns, end_ns))
        self._writer.flush()
        if self.viewer_every and len(records):
            # steps 0, k, 2k, ... of each episode (one episode: a plain slice, the common case and cheaper)
            shown = slice(None, None, self.viewer_every) if len(ids) == 1 else records["step"] % self.viewer_every == 0
            self._viewer_pending.append(records.view(np.uint8).reshape(len(records), -1)[shown])
            self._viewer_lifetimes.append(np.repeat(lifetimes, lengths)[shown])
            self._viewer_pending_steps += len(self._viewer_pending[-1])
            if self._viewer_pending_steps >= VIEWER_BATCH_STEPS:
                self._write_viewer()

    def _write_steps(self, records: np.ndarray, lengths: list[int], metas: list[EpisodeMeta],
                     ids: list[int]) -> tuple[list[tuple[int, int]], np.ndarray]:
        """Fill in the per-episode fields of consecutive episodes' step records (`lengths` rows each) and write them
        as chunk(s). Each episode starts on the file clock EPISODE_GAP_NS after the previous one's last message.
        Returns each episode's first and last log time (ns) and its arrow lifetime (ns, `arrow_lifetime_ns`)."""
        t = np.ascontiguousarray(records["t"])
        times, lifetimes, lo = [], np.zeros(len(lengths), np.uint64), 0
        for meta, instance, length in zip(metas, ids, lengths):
            start = self._next_start_ns
            if length:
                hi = lo + length
                offset = np.maximum(t[lo:hi] - t[lo], 0.0)
                offset *= 1e9
                log_ns = np.round(offset, out=offset).astype(np.uint64)
                log_ns += np.uint64(start)
                episode = records[lo:hi]
                episode["log_time"] = episode["publish_time"] = log_ns
                episode["episode"], episode["instance"] = meta.index, instance
                episode["step"] = self._arange(length)
                episode["sequence"] = self._step_sequence + episode["step"]
                self._step_sequence = (self._step_sequence + length) % 2**32  # MCAP sequences are u32
                lifetimes[len(times)] = arrow_lifetime_ns(log_ns, self.viewer_every)
                end = int(log_ns.max())
                lo = hi
            else:
                end = start
            times.append((start, end))
            self._next_start_ns = end + EPISODE_GAP_NS
        per_chunk = max(1, CHUNK_TARGET_BYTES // self._layout.size)
        for lo in range(0, len(records), per_chunk):
            chunk = records[lo : lo + per_chunk]
            self._writer.add_chunk([MessageBlock(self._step_channel, np.ascontiguousarray(chunk["log_time"]),
                                                 chunk.tobytes(), np.full(len(chunk), chunk.itemsize))])
        return times, lifetimes

    def _arange(self, n: int) -> np.ndarray:
        """0 .. n - 1 (a view of a cached range, for the step and sequence fields)."""
        if len(self._range) < n:
            self._range = np.arange(max(n, 2 * len(self._range)), dtype=np.uint32)
        return self._range[:n]

    def _write_viewer(self) -> None:
        """Encode and write the viewer messages of every episode ended since the last batch."""
        if not self._viewer_pending:
            return
        records = np.concatenate(self._viewer_pending).view(self._layout.dtype)[:, 0]
        lifetimes = np.concatenate(self._viewer_lifetimes)
        self._viewer_pending, self._viewer_lifetimes, self._viewer_pending_steps = [], [], 0
        # aligned copies: numpy works far slower on the packed record fields than on plain arrays
        columns = [np.ascontiguousarray(records[name]) for name in _VIEWER_FIELDS] + [lifetimes]
        for lo in range(0, len(records), VIEWER_BATCH_STEPS):
            sequence = self._viewer_sequence + self._arange(min(VIEWER_BATCH_STEPS, len(records) - lo))
            self._viewer_sequence = (self._viewer_sequence + len(sequence)) % 2**32
            self._writer.add_chunk(viewer_blocks(self._viewer_channels, sequence,
                                                 *(c[lo : lo + VIEWER_BATCH_STEPS] for c in columns)))
        self._writer.flush()

    def sync(self) -> None:
        """Everything is written as it arrives: nothing to wait for."""

    def close(self) -> None:
        """The remaining viewer batch, the summary and the footer."""
        try:
            self._write_viewer()
            self._writer.finish()
        finally:
            self._file.close()
