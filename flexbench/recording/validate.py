"""Check a flexbench recording: schemas, message counts, and that every episode record matches its messages."""

from __future__ import annotations

import functools
import math
from collections import Counter
from pathlib import Path

import numpy as np

from flexbench.recording.errors import DatasetError
from flexbench.recording.layout import EpisodeInfo, episode_arrays, parse_episode_info, step_channel_id
from flexbench.recording.reader import McapFile
from flexbench.recording.schema import EPISODE_METADATA, RUN_METADATA, step_file_descriptor_set
from flexbench.recording.viewer import FORCE_TOPIC, TF_TOPIC, viewer_schemas


def validate(path: str | Path) -> list[str]:
    """One line per problem found (empty: the file is a valid recording). DatasetError if it cannot be read."""
    path = Path(path)
    with McapFile(path) as file:
        try:
            step_channel = step_channel_id(path, file)
        except DatasetError as exc:
            return [str(exc).removeprefix(f"{path}: ")]
        summary, problems = file.summary, []
        if summary.schemas[summary.channels[step_channel].schema_id].data != step_file_descriptor_set():
            problems.append("the flexbench.Step schema data differs from flexbench.Step v1's descriptor")
        runs = [i for i in summary.metadata_indexes if i.name == RUN_METADATA]
        if len(runs) != 1:
            problems.append(f"{len(runs)} {RUN_METADATA} records, expected 1")
        run = file.metadata(runs[0]).metadata if runs else {}
        viewer_every = run.get("viewer_every", "0")
        if not viewer_every.isdigit():
            problems.append(f"{RUN_METADATA} field viewer_every = {viewer_every!r} is not a whole number")
        viewer_every = int(viewer_every) if viewer_every.isdigit() else 0
        channel_of = {c.topic: c for c in summary.channels.values()}
        for topic, (name, _) in viewer_schemas().items():
            if viewer_every and topic not in channel_of:
                problems.append(f"viewer_every is {viewer_every} but there is no {topic} channel")
            elif topic in channel_of:
                schema = summary.schemas.get(channel_of[topic].schema_id)
                if schema is None or schema.name != name or schema.encoding != "protobuf":
                    problems.append(f"{topic} should carry {name} (protobuf), carries {schema and schema.name!r}")
        infos: list[EpisodeInfo] = []
        for index in summary.metadata_indexes:
            if index.name == EPISODE_METADATA:
                try:
                    infos.append(parse_episode_info(path, file.metadata(index).metadata))
                except DatasetError as exc:
                    problems.append(str(exc).removeprefix(f"{path}: "))
        problems += _check_episode_table(infos)
        counts = _count_messages(path, file, problems)
        stated = dict(summary.statistics.channel_message_counts) if summary.statistics else {}
        for channel_id in set(counts) | set(stated):
            topic = summary.channels[channel_id].topic if channel_id in summary.channels else f"channel {channel_id}"
            if counts.get(channel_id, 0) != stated.get(channel_id, 0):
                problems.append(f"{topic}: {counts.get(channel_id, 0)} messages in the chunks, the statistics say "
                                f"{stated.get(channel_id, 0)}")
        total = sum(i.length for i in infos)
        if counts.get(step_channel, 0) != total:
            problems.append(f"{counts.get(step_channel, 0)} step messages, the episode records add up to {total}")
        by_offset = {c.chunk_start_offset: c for c in summary.chunk_indexes}
        # viewer chunks span several episodes: keep the last few decompressed
        chunk_messages = functools.lru_cache(maxsize=4)(lambda offset: file.chunk_messages(by_offset[offset]))
        for info in infos:
            problems += _check_episode(path, file, chunk_messages, info, step_channel, viewer_every, channel_of)
    return problems


def _check_episode_table(infos: list[EpisodeInfo]) -> list[str]:
    problems = []
    repeated = sorted(k for k, n in Counter(i.meta.index for i in infos).items() if n > 1)
    if repeated:
        problems.append(f"episode indices repeat: {repeated}")
    for before, after in zip(infos, infos[1:]):
        if after.start_time_ns <= before.end_time_ns:
            problems.append(f"episodes {before.meta.index} and {after.meta.index} overlap in log time")
    for info in infos:
        if info.end_time_ns < info.start_time_ns:
            problems.append(f"episode {info.meta.index}: ends before it starts")
    return problems


def _count_messages(path: Path, file: McapFile, problems: list[str]) -> dict[int, int]:
    """Messages per channel over every readable chunk; an unreadable chunk is a problem."""
    counts: dict[int, int] = {}
    for chunk in file.summary.chunk_indexes:
        try:
            messages = file.chunk_messages(chunk)
        except DatasetError as exc:
            problems.append(str(exc).removeprefix(f"{path}: "))
            continue
        for message in messages:
            counts[message.channel_id] = counts.get(message.channel_id, 0) + 1
    return counts


def _check_episode(path: Path, file: McapFile, chunk_messages, info: EpisodeInfo, step_channel: int,
                   viewer_every: int, channel_of: dict) -> list[str]:
    where = f"episode {info.meta.index}"
    chunks = [c for c in file.summary.chunk_indexes
              if c.message_start_time <= info.end_time_ns and c.message_end_time >= info.start_time_ns]
    try:
        messages = [m for c in chunks for m in chunk_messages(c.chunk_start_offset)]
        arrays = episode_arrays(path, info, messages, step_channel)
    except DatasetError as exc:
        return [str(exc).removeprefix(f"{path}: ")]
    problems = []
    bad = [name for name, a in arrays.items() if a.dtype.kind == "f" and not np.isfinite(a).all()]
    if bad:
        problems.append(f"{where}: non-finite values in {', '.join(bad)}")
    if (np.diff(arrays["t"]) < 0).any():
        problems.append(f"{where}: simulated time t decreases")
    if viewer_every:
        expected = math.ceil(info.length / viewer_every)
        for topic in (TF_TOPIC, FORCE_TOPIC):
            channel = channel_of.get(topic)
            found = sum(1 for m in messages if channel is not None and m.channel_id == channel.id
                        and info.start_time_ns <= m.log_time <= info.end_time_ns)
            if channel is not None and found != expected:
                problems.append(f"{where}: {found} {topic} messages, expected {expected} (every {viewer_every} steps)")
    return problems
