"""Read flexbench MCAP recordings back as episodes of numpy arrays, with random access through the index.

`McapEpisodes(path)` reads the summary and the small per-episode Metadata records at open; `episodes[k]`
then decompresses only the chunk(s) whose time range covers episode k (episodes never overlap in log time).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap.records import ChunkIndex

from flexbench.recording.errors import DatasetError
from flexbench.recording.reader import McapFile, RawMessage
from flexbench.recording.recorder import EpisodeMeta
from flexbench.recording.schema import (
    EPISODE_METADATA,
    RUN_METADATA,
    SCHEMA_VERSION_KEY,
    STEP_SCHEMA_NAME,
    STEP_SCHEMA_VERSION,
    STEP_TOPIC,
    decode_steps,
)

_ARRAYS = ("t", "state", "force", "point", "reward", "q", "qd", "link_pose", "success", "active")


@dataclass(frozen=True)
class EpisodeInfo:
    """One `flexbench.episode` Metadata record, parsed."""

    meta: EpisodeMeta
    instance: int
    succeeded: bool
    chi: float
    length: int
    start_time_ns: int
    end_time_ns: int


@dataclass
class Episode:
    """One recorded episode: per-step arrays with T rows (row k = control step k) and its metadata."""

    meta: EpisodeMeta
    instance: int
    succeeded: bool  # the episode's outcome, as passed to end_episode
    chi: float
    t: np.ndarray  # (T,) simulated s
    state: np.ndarray  # (T, 6)
    force: np.ndarray  # (T, 3) N, world frame: the action
    point: np.ndarray  # (T, 3) m, world frame
    reward: np.ndarray  # (T,)
    q: np.ndarray  # (T,)
    qd: np.ndarray  # (T,)
    link_pose: np.ndarray  # (T, 7) x, y, z, qw, qx, qy, qz
    success: np.ndarray  # (T,) bool, per step
    active: np.ndarray  # (T,) bool, per step

    def __len__(self) -> int:
        return len(self.t)


def parse_episode_info(path: Path, record: dict[str, str]) -> EpisodeInfo:
    """An EpisodeInfo from a Metadata record's key/values; DatasetError naming the bad field."""
    def get(key: str, kind: type):
        if key not in record:
            raise DatasetError(f"{path}: {EPISODE_METADATA} record lacks the field {key!r}")
        value = record[key]
        try:
            if kind is bool:
                if value not in ("true", "false"):
                    raise ValueError
                return value == "true"
            return kind(value)
        except ValueError:
            raise DatasetError(f"{path}: {EPISODE_METADATA} field {key!r} = {value!r} is not a valid {kind.__name__}") from None

    meta = EpisodeMeta(**{f.name: get(f.name, int if f.type in ("int", int) else str) for f in fields(EpisodeMeta)})
    return EpisodeInfo(meta, get("instance", int), get("success", bool), get("chi", float), get("length", int),
                       get("start_time_ns", int), get("end_time_ns", int))


def step_channel_id(path: Path, file: McapFile) -> int:
    """The id of the `/flexbench/step` channel, checked to carry flexbench.Step v1; DatasetError otherwise."""
    channels = [c for c in file.summary.channels.values() if c.topic == STEP_TOPIC]
    if not channels:
        topics = sorted({c.topic for c in file.summary.channels.values()}) or ["none"]
        raise DatasetError(f"{path}: not a flexbench recording: no {STEP_TOPIC} channel (topics: {', '.join(topics)})")
    channel = channels[0]
    schema = file.summary.schemas.get(channel.schema_id)
    if schema is None or schema.name != STEP_SCHEMA_NAME or schema.encoding != "protobuf":
        found = "no schema" if schema is None else f"schema {schema.name!r} ({schema.encoding or 'no encoding'})"
        raise DatasetError(f"{path}: {STEP_TOPIC} has {found}; expected {STEP_SCHEMA_NAME} (protobuf)")
    version = channel.metadata.get(SCHEMA_VERSION_KEY)
    if version != STEP_SCHEMA_VERSION:
        raise DatasetError(f"{path}: {STEP_TOPIC} carries {STEP_SCHEMA_NAME} version {version!r}; this flexbench "
                           f"reads version {STEP_SCHEMA_VERSION!r}")
    return channel.id


def episode_arrays(path: Path, info: EpisodeInfo, messages: list[RawMessage], channel_id: int) -> dict[str, np.ndarray]:
    """The per-step arrays of one episode from its step messages, checked for count, order and identity."""
    data = [m for m in messages if m.channel_id == channel_id and info.start_time_ns <= m.log_time <= info.end_time_ns]
    where = f"{path}: episode {info.meta.index}"
    try:
        steps = decode_steps(b"".join(m.data for m in data))
    except ValueError as exc:
        raise DatasetError(f"{where}: {STEP_TOPIC} message is not a flexbench.Step v1: {exc}") from None
    steps = steps[np.argsort(steps["step"], kind="stable")]
    if len(steps) != info.length or not (steps["step"] == np.arange(info.length)).all():
        raise DatasetError(f"{where}: {len(steps)} step messages found, the episode record says {info.length}")
    if len(steps) and not ((steps["episode"] == info.meta.index).all() and (steps["instance"] == info.instance).all()):
        raise DatasetError(f"{where}: step messages name another episode or instance than the episode record")
    return {name: steps[name].astype(bool) if name in ("success", "active") else steps[name].copy() for name in _ARRAYS}


class McapEpisodes:
    """The episodes of one flexbench recording: `len`, iteration and `episodes[k]` (random access)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.file = McapFile(self.path)
        try:
            self._step_channel = step_channel_id(self.path, self.file)
            self.run: dict[str, str] = {}
            infos = []
            for index in self.file.summary.metadata_indexes:
                if index.name == RUN_METADATA:
                    self.run = self.file.metadata(index).metadata
                elif index.name == EPISODE_METADATA:
                    infos.append(parse_episode_info(self.path, self.file.metadata(index).metadata))
            self.infos: list[EpisodeInfo] = infos
        except DatasetError:
            self.file.close()
            raise
        self._cached: tuple[int, list[RawMessage]] | None = None  # the last chunk read (offset, messages)

    def __len__(self) -> int:
        return len(self.infos)

    def __getitem__(self, k: int) -> Episode:
        if not -len(self) <= k < len(self):
            raise IndexError(f"episode {k} out of range: {self.path} holds {len(self)} episodes")
        info = self.infos[k]
        messages: list[RawMessage] = []
        for chunk in self._chunks_for(info):
            messages.extend(self._chunk_messages(chunk))
        arrays = episode_arrays(self.path, info, messages, self._step_channel)
        return Episode(meta=info.meta, instance=info.instance, succeeded=info.succeeded, chi=info.chi, **arrays)

    def __iter__(self) -> Iterator[Episode]:
        for k in range(len(self)):
            yield self[k]

    def _chunks_for(self, info: EpisodeInfo) -> list[ChunkIndex]:
        return [c for c in self.file.summary.chunk_indexes
                if c.message_start_time <= info.end_time_ns and c.message_end_time >= info.start_time_ns
                and (not c.message_index_offsets or self._step_channel in c.message_index_offsets)]

    def _chunk_messages(self, chunk: ChunkIndex) -> list[RawMessage]:
        if self._cached is None or self._cached[0] != chunk.chunk_start_offset:
            self._cached = (chunk.chunk_start_offset, self.file.chunk_messages(chunk))
        return self._cached[1]

    def torch_dataset(self):
        """A torch Dataset of transitions (state, action, reward, next_state, done) over every episode."""
        from flexbench.datasets.torch_dataset import McapStepDataset

        return McapStepDataset(self)

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> McapEpisodes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
