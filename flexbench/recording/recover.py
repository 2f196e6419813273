"""Rewrite a damaged or truncated flexbench recording into a valid, indexed MCAP file.

The recorder writes the step chunk(s) of the episodes ending in a step before their Metadata records and flushes
after them, so an episode is complete exactly when its record survived and its step messages check out (count,
order, identity); episodes ended together share chunks, each takes its own log-time range from them.
`recover` scans the file front to back (`reader.scan`), copies schemas, channels, the run record and
attachments, and copies each complete episode's step messages and record. The viewer topics (written in batches,
so the last ones may be missing after a kill) are rebuilt from the step records; nothing else is kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Attachment, Channel, Metadata, Schema

from flexbench.recording.errors import DatasetError
from flexbench.recording.layout import episode_arrays, parse_episode_info
from flexbench.recording.reader import Damage, RawMessage, scan
from flexbench.recording.schema import EPISODE_METADATA, RUN_METADATA, STEP_TOPIC, decode_steps
from flexbench.recording.viewer import FORCE_TOPIC, TF_TOPIC, viewer_blocks
from flexbench.recording.writer import McapWriter, MessageBlock


@dataclass
class RecoverReport:
    """What `recover` kept and what it left out, one line per problem."""

    kept: list[int] = field(default_factory=list)  # EpisodeMeta.index of each episode written
    dropped: list[str] = field(default_factory=list)  # episodes whose record survived but whose data did not
    damage: list[str] = field(default_factory=list)  # records skipped, and where the scan stopped
    unfinished_steps: int = 0  # step messages after the last episode record (an episode that never ended)


def _copy_chunk(writer: McapWriter, messages: list[RawMessage]) -> None:
    by_channel: dict[int, list[tuple[int, int, int, bytes]]] = {}
    for m in messages:
        by_channel.setdefault(m.channel_id, []).append((m.sequence, m.log_time, m.publish_time, m.data))
    writer.add_chunk([MessageBlock.from_messages(cid, msgs) for cid, msgs in by_channel.items()])


def recover(source: str | Path, target: str | Path) -> RecoverReport:
    """Write every complete episode of `source` (and its run record, attachments) to a new file `target`."""
    source, target = Path(source), Path(target)
    if target.exists() and source.exists() and target.resolve() == source.resolve():
        raise DatasetError(f"{target}: the output must be a new file, not the damaged input")
    report = RecoverReport()
    partial = target.with_name(target.name + ".partial")
    try:
        with open(partial, "wb") as out:
            writer = McapWriter(out)
            channels: dict[int, Channel] = {}
            viewer_every = 0
            pending: list[list[RawMessage]] = []  # chunks since the last episode record, in file order
            for offset, item in scan(source):
                if isinstance(item, Schema):
                    writer.add_schema(item.name, item.encoding, item.data, schema_id=item.id)
                elif isinstance(item, Channel) and item.id not in channels:
                    channels[item.id] = item
                    writer.add_channel(item.topic, item.message_encoding, item.schema_id, item.metadata, item.id)
                elif isinstance(item, Attachment):
                    writer.add_attachment(item.name, item.media_type, item.data, item.log_time, item.create_time)
                elif isinstance(item, Metadata) and item.name != EPISODE_METADATA:
                    writer.add_metadata(item.name, item.metadata)
                    if item.name == RUN_METADATA and item.metadata.get("viewer_every", "").isdigit():
                        viewer_every = int(item.metadata["viewer_every"])
                elif isinstance(item, Metadata):
                    _recover_episode(source, writer, item, pending, channels, viewer_every, report)
                    pending = [chunk for chunk in pending if chunk]
                elif isinstance(item, Damage):
                    report.damage.append(f"byte {offset}: {item.reason}")
                else:
                    pending.append(item)
            step_ids = {c.id for c in channels.values() if c.topic == STEP_TOPIC}
            if not step_ids:
                raise DatasetError(f"{source}: no {STEP_TOPIC} channel survived: nothing to recover")
            report.unfinished_steps = sum(m.channel_id in step_ids for chunk in pending for m in chunk)
            writer.finish()
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return report


def _recover_episode(source: Path, writer: McapWriter, record: Metadata, pending: list[list[RawMessage]],
                     channels: dict[int, Channel], viewer_every: int, report: RecoverReport) -> None:
    """Copy the episode of one surviving record if its step messages check out, with its viewer messages
    rebuilt; consume its messages from `pending`."""
    try:
        info = parse_episode_info(source, record.metadata)
    except DatasetError as exc:
        report.dropped.append(str(exc))
        return
    viewer = {c.topic: c.id for c in channels.values() if c.topic in (TF_TOPIC, FORCE_TOPIC)}
    inside = [[m for m in chunk if info.start_time_ns <= m.log_time <= info.end_time_ns
               and m.channel_id not in viewer.values()] for chunk in pending]
    pending[:] = [[m for m in chunk if m.log_time > info.end_time_ns] for chunk in pending]
    step_ids = [c.id for c in channels.values() if c.topic == STEP_TOPIC]
    steps = [m for chunk in inside for m in chunk if step_ids and m.channel_id == step_ids[0]]
    try:
        if not step_ids:
            raise DatasetError(f"{source}: episode {info.meta.index}: no {STEP_TOPIC} channel survived")
        arrays = episode_arrays(source, info, steps, step_ids[0])
    except DatasetError as exc:
        report.dropped.append(str(exc))
        return
    for chunk in inside:
        if chunk:
            _copy_chunk(writer, chunk)
    if viewer_every and len(viewer) == 2 and steps:
        order = np.argsort(decode_steps(b"".join(m.data for m in steps))["step"], kind="stable")
        log = np.array([m.log_time for m in steps], np.uint64)[order]
        publish = np.array([m.publish_time for m in steps], np.uint64)[order]
        shown = np.flatnonzero(np.arange(len(steps)) % viewer_every == 0)
        writer.add_chunk(viewer_blocks(viewer, log[shown], publish[shown], shown, arrays["link_pose"][shown],
                                       arrays["force"][shown], arrays["point"][shown]))
    writer.add_metadata(record.name, record.metadata)
    report.kept.append(info.meta.index)
