"""How episodes lie in a flexbench MCAP file: the step channel, the episode records, and the checks that tie an
episode's record to its step messages. Shared by the reader, `recover` and `validate`."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from flexbench.recording.errors import DatasetError
from flexbench.recording.reader import McapFile, RawMessage
from flexbench.recording.recorder import EpisodeMeta
from flexbench.recording.schema import (
    EPISODE_METADATA,
    SCHEMA_VERSION_KEY,
    STEP_SCHEMA_NAME,
    STEP_SCHEMA_VERSION,
    STEP_TOPIC,
    decode_steps,
)

STEP_ARRAYS = ("t", "state", "force", "point", "reward", "q", "qd", "link_pose", "success", "active")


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
            raise DatasetError(
                f"{path}: {EPISODE_METADATA} field {key!r} = {value!r} is not a valid {kind.__name__}"
            ) from None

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
    return {name: steps[name].astype(bool) if name in ("success", "active") else steps[name].copy()
            for name in STEP_ARRAYS}


