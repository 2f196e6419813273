"""The step record and the episode identity: what the force-space env hands a recorder, defined once.

`StepRecord` is a struct of arrays with a leading row axis (instances of a batched env for one control step, or
the steps of one recorded episode); each field's dtype and per-row shape is declared on the field itself and
listed by `STEP_RECORD_FIELDS`. The env fills one, the recorder copies it into its MCAP records
(`flexbench.recording.schema` maps every field to a protobuf field of flexbench.Step), and the episode reader gives
one back. Wave 2 appends its fields here (arm joint positions and velocities, end-effector pose, gripper opening,
contact flags): a new field is a new line below, a new protobuf number in the schema and a new schema version.

Positions are in the episode frame: the world frame translated to the episode's scene root (the object's base
today; the robot's base once robots exist), with the world's axes, so z is up and forces and states keep their
components. `EpisodeMeta.origin` is that root in the scene world (batched envs place instances on a grid) and
`EpisodeMeta.object_pose` the object's base in the episode frame.
"""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass, field, fields

import numpy as np

STATE_DIM = 6  # the FLEX state: the axis direction h (3) and the displacement or radius s (3)


def _column(dtype: str, shape: tuple[int, ...], doc: str):
    """A StepRecord field: its dtype and per-row shape, as field metadata."""
    return field(metadata={"dtype": dtype, "shape": shape, "doc": doc})


@dataclass
class StepRecord:
    """One row per instance (or per step): every array has the same leading length."""

    t: np.ndarray = _column("float64", (), "simulated time of the episode, s")
    state: np.ndarray = _column("float64", (STATE_DIM,), "the FLEX state after the step")
    force: np.ndarray = _column("float64", (3,), "force applied during the step, N (the action)")
    point: np.ndarray = _column("float64", (3,), "force application point, m, episode frame")
    reward: np.ndarray = _column("float64", (), "reward of the step")
    q: np.ndarray = _column("float64", (), "target joint position, m or rad")
    qd: np.ndarray = _column("float64", (), "target joint velocity, m/s or rad/s")
    link_pose: np.ndarray = _column("float64", (7,), "target link x, y, z (m, episode frame), qw, qx, qy, qz")
    success: np.ndarray = _column("bool", (), "the joint is past its success opening")
    active: np.ndarray = _column("bool", (), "the episode was running during the step")

    @classmethod
    def zeros(cls, n: int) -> StepRecord:
        """A record of `n` rows of zeros (False for flags)."""
        return cls(**{f.name: np.zeros((n, *f.shape), f.dtype) for f in STEP_RECORD_FIELDS})

    def __len__(self) -> int:
        return len(self.t)

    def arrays(self) -> tuple[np.ndarray, ...]:
        """Every field's array, in field order (one C call: the recorder takes them every control step)."""
        return _arrays(self)

    def check(self, n: int) -> None:
        """ValueError naming every field whose shape is not (n, *its shape) (cheap: called every control step)."""
        if [getattr(getattr(self, name), "shape", None) for name in STEP_RECORD_NAMES] == _shapes(n):
            return
        bad = [f"{f.name} {np.shape(getattr(self, f.name))} (expected {(n, *f.shape)})" for f in STEP_RECORD_FIELDS
               if np.shape(getattr(self, f.name)) != (n, *f.shape)]
        raise ValueError(f"step record of {n} rows: wrong shapes: {'; '.join(bad)}")


@dataclass(frozen=True)
class RecordField:
    """One StepRecord field: name, numpy dtype name, per-row shape, meaning."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    doc: str

    @property
    def width(self) -> int:
        """Values per row."""
        return int(np.prod(self.shape, dtype=np.int64))


STEP_RECORD_FIELDS: tuple[RecordField, ...] = tuple(
    RecordField(f.name, f.metadata["dtype"], f.metadata["shape"], f.metadata["doc"]) for f in fields(StepRecord)
)
STEP_RECORD_NAMES = tuple(f.name for f in STEP_RECORD_FIELDS)
_arrays = operator.attrgetter(*STEP_RECORD_NAMES)


@functools.lru_cache(maxsize=64)
def _shapes(n: int) -> list[tuple[int, ...]]:
    """The shape of every StepRecord field for n rows."""
    return [(n, *f.shape) for f in STEP_RECORD_FIELDS]


@dataclass(frozen=True)
class EpisodeMeta:
    """What identifies an episode and places it: written to its Metadata record and returned by the reader."""

    index: int
    seed: int
    backend: str
    sim_version: str
    object_id: str
    category: str
    joint_type: str
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the episode frame's origin in the scene world, m
    object_pose: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # object base x, y, z (m), yaw (rad)
