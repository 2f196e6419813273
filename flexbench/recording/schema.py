"""The flexbench.Step v1 message: one control step of one instance, as recorded on `/flexbench/step`.

Encoding: protobuf (proto3), schema name `flexbench.Step`, schema data a FileDescriptorSet, so Foxglove and any
protobuf reader decode and plot it (e.g. `/flexbench/step.force[0]`). The channel carries the metadata
`flexbench.schema_version = "1"`; readers refuse other versions. Every field is written explicitly with a fixed
width (fixed32, double, packed doubles of fixed count, bool as one byte), so every message has `STEP_SIZE` bytes
and whole episodes are encoded and decoded as numpy structured arrays (the recorder buffers steps directly in
the record layout, `step_record_layout`).

    message Step {
      fixed32 episode = 1;             // EpisodeMeta.index
      fixed32 instance = 2;            // row of the batched env
      fixed32 step = 3;                // 0 .. length-1 within the episode
      double t = 4;                    // simulated time, s (as the env passed it)
      repeated double state = 5;       // 6: the FLEX state
      repeated double force = 6;       // 3: applied world force, N (the action)
      repeated double point = 7;       // 3: world application point, m
      double reward = 8;
      double q = 9;                    // target joint position, m or rad
      double qd = 10;                  // target joint velocity
      repeated double link_pose = 11;  // 7: x, y, z, qw, qx, qy, qz of the target link
      bool success = 12;
      bool active = 13;
    }
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from flexbench.recording.wire import FixedFields, message_record_head

STEP_TOPIC = "/flexbench/step"
STEP_SCHEMA_NAME = "flexbench.Step"
STEP_SCHEMA_VERSION = "1"
SCHEMA_VERSION_KEY = "flexbench.schema_version"
RUN_METADATA = "flexbench.run"
EPISODE_METADATA = "flexbench.episode"


@dataclass(frozen=True)
class StepField:
    """One field of flexbench.Step: protobuf number and kind; `width` doubles for packed repeated fields."""

    name: str
    number: int
    kind: str  # "fixed32" | "double" | "bool"
    width: int = 1


STEP_FIELDS = (
    StepField("episode", 1, "fixed32"),
    StepField("instance", 2, "fixed32"),
    StepField("step", 3, "fixed32"),
    StepField("t", 4, "double"),
    StepField("state", 5, "double", 6),
    StepField("force", 6, "double", 3),
    StepField("point", 7, "double", 3),
    StepField("reward", 8, "double"),
    StepField("q", 9, "double"),
    StepField("qd", 10, "double"),
    StepField("link_pose", 11, "double", 7),
    StepField("success", 12, "bool"),
    StepField("active", 13, "bool"),
)



def _step_layout() -> FixedFields:
    layout = FixedFields()
    for f in STEP_FIELDS:
        if f.kind == "fixed32":
            layout.fixed32(f.number, f.name)
        elif f.kind == "bool":
            layout.boolean(f.number, f.name)
        else:
            layout.doubles(f.number, f.name, f.width)
    return layout


STEP_LAYOUT = _step_layout()
STEP_SIZE = STEP_LAYOUT.size


def step_record_layout(channel_id: int) -> FixedFields:
    """A whole MCAP Message record carrying one flexbench.Step on `channel_id`: the recorder buffers steps in
    this layout, so an episode's records are its buffer rows with the per-episode fields filled in."""
    return message_record_head(channel_id, STEP_SIZE).extend(STEP_LAYOUT)


def decode_steps(data: bytes) -> np.ndarray:
    """Structured array (T,) of back-to-back flexbench.Step messages; ValueError if the layout is not v1's."""
    steps = STEP_LAYOUT.decode(data)
    for f in STEP_FIELDS:
        if f.kind == "bool" and (steps[f.name] > 1).any():
            raise ValueError(f"field {f.name!r} holds a value other than 0 or 1")
    return steps


def step_file_descriptor_set() -> bytes:
    """The serialized FileDescriptorSet of flexbench.Step: the MCAP schema data."""
    proto = descriptor_pb2.FileDescriptorProto(name="flexbench/step_v1.proto", package="flexbench", syntax="proto3")
    message = proto.message_type.add(name="Step")
    F = descriptor_pb2.FieldDescriptorProto
    kinds = {"fixed32": F.TYPE_FIXED32, "double": F.TYPE_DOUBLE, "bool": F.TYPE_BOOL}
    for f in STEP_FIELDS:
        label = F.LABEL_REPEATED if f.width > 1 else F.LABEL_OPTIONAL
        message.field.add(name=f.name, number=f.number, type=kinds[f.kind], label=label)
    return descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()


def step_message_class() -> type:
    """A protobuf class for flexbench.Step built from the schema data (what a generic protobuf reader does)."""
    files = descriptor_pb2.FileDescriptorSet.FromString(step_file_descriptor_set())
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(STEP_SCHEMA_NAME))
