"""McapRecorder: batched episodes of the force-space env into one crash-safe MCAP file.

Steps are staged step-major (one contiguous row of every instance's record per control step) in preallocated
arrays that already have the byte layout of their MCAP records (`flexbench.recording.schema.step_record_layout`;
no per-step Python objects). `end_episodes` hands the records of the episodes that ended in a step to the file's
writing half (`flexbench.recording.episode_file.EpisodeFile`), by default in a writer process
(`flexbench.recording.writer_process`, so encoding and compression do not hold the simulator's GIL): it fills in
the per-episode fields, writes them as shared zstd chunk(s) followed by one Metadata record each and flushes once,
so a kill loses only episodes that had not ended (or, if the writer process is killed too, those still in its
pipe). `writer_process=False` writes in the calling process instead.

File layout (all documented choices):
- `/flexbench/step`, `flexbench.Step` v2 (see `flexbench.recording.schema`): one message per row, a
  `flexbench.records.StepRecord` row with positions in the episode frame. The env logs row 0 of every episode
  with `log_initial` (the state before any force: t 0, zero force and reward), then one row per control step, so
  an episode of T control steps has T + 1 rows and every force has its state.
- `/tf` (`foxglove.FrameTransforms`) and `/flexbench/force` (`foxglove.SceneUpdate` arrow) every `viewer_every`-th
  step of each episode (steps 0, k, 2k, ...; default VIEWER_EVERY = 4, i.e. 5 Hz; 0 turns them off), in the
  episode frame; each arrow lives until the next one is due (k control steps), so none outlasts its episode; see
  `flexbench.recording.viewer`. They are derived data: the recorder encodes them `VIEWER_BATCH_STEPS` shown steps
  at a time (several episodes per chunk), after the episodes' own chunks, so their per-episode cost is shared;
  after a kill, `recover` rebuilds the missing ones from the step records.
- log_time (ns) = the recording's wall-clock start (`time.time_ns()` when the file is opened) + the simulated
  time on the file's clock: episodes are laid one after another on it, each starting `EPISODE_GAP_NS` after the
  previous one's last message, and within an episode a row sits at (t - t of its first row) after the episode's
  start. Times are monotonic within a file and episodes never overlap. publish_time = log_time, and every
  channel's `sequence` counts its messages over the whole file (the env's own t is in the step message).
- Metadata `flexbench.run` once (versions, git commit, viewer_every, the caller's run_meta: strings as they are,
  anything else as JSON), then one `flexbench.episode` per episode (EpisodeMeta fields, instance, success, chi,
  length, start_time_ns, end_time_ns): a surviving episode record means the episode's chunks were written before
  it. Attachments (resolved config, URDFs) follow the run record.
"""

from __future__ import annotations

import json
import operator
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from flexbench.recording.closing import ClosesOnExit
from flexbench.records import STEP_RECORD_NAMES, EpisodeMeta, StepRecord
from flexbench.recording.episode_file import STEP_CHANNEL_ID, EpisodeFile
from flexbench.recording.schema import STEP_SCHEMA_NAME, STEP_SCHEMA_VERSION, step_record_layout
from flexbench.recording.writer_process import WriterProcess

# Default viewer rate: /tf and force arrows every 4th control step (5 Hz of the 20 Hz control). A shown step costs
# about 2 us inside an env loop (both messages, encoded and compressed; about 0.5 us per control step at this rate,
# against about 1 us for the rest of the recorder), so showing every step would triple the recorder's cost; the full
# per-step record on /flexbench/step is always 20 Hz.
VIEWER_EVERY = 4
_INITIAL_CAPACITY = 256  # staged control steps
_INITIAL_WIDTH = 16  # staged instances
_RECORDING_LIBRARIES = ("mcap", "foxglove-schemas-protobuf", "protobuf", "zstandard", "pyarrow")


def run_metadata(run_meta: dict[str, Any], viewer_every: int) -> dict[str, str]:
    """The `flexbench.run` record: versions and git commit (flexbench.runs.versions plus the recording
    libraries), the step schema, then the caller's fields (non-strings as JSON)."""
    from flexbench.runs import versions

    # plain str (torch's version is a str subclass: pickled to the writer process, it would import torch there)
    out = {f"{name}_version" if name != "git_commit" else name: str(value) for name, value in versions().items()}
    for name in _RECORDING_LIBRARIES:
        try:
            out[f"{name}_version"] = version(name)
        except PackageNotFoundError:
            out[f"{name}_version"] = "not installed"
    out.update(step_schema=f"{STEP_SCHEMA_NAME} v{STEP_SCHEMA_VERSION}", viewer_every=str(viewer_every))
    for key, value in run_meta.items():
        out[str(key)] = str(value) if isinstance(value, str) else json.dumps(value, sort_keys=True, default=str)
    return out


class McapRecorder(ClosesOnExit):
    """Record batched force-space episodes to `path` (see the module docstring for the file layout).

    Call `log_step` once per control step with every instance's row (a `StepRecord`); rows whose instance has no
    open episode are ignored. `end_episodes` writes and flushes the episodes that ended in a step. Use as a context
    manager or call `close()` in a finally.
    """

    def __init__(self, path: str | Path, run_meta: dict, attachments: dict[str, bytes] | None = None,
                 viewer_every: int = VIEWER_EVERY, writer_process: bool = True) -> None:
        if viewer_every < 0:
            raise ValueError(f"viewer_every must be >= 0 (0: no viewer topics), got {viewer_every}")
        self.path = Path(path)
        self.viewer_every = viewer_every
        args = (self.path, run_metadata(run_meta, viewer_every), dict(attachments or {}), viewer_every)
        self._file: EpisodeFile | WriterProcess = WriterProcess(*args) if writer_process else EpisodeFile(*args)
        self._open: dict[int, EpisodeMeta] = {}  # the open episode of each instance
        self._layout = step_record_layout(STEP_CHANNEL_ID)
        # Step-major staging: row k of `_log` holds control step k's records of every instance, so a step is one
        # contiguous write. The episode on instance i holds rows `_start[i]` .. `_k - 1` of column i, after its
        # row 0 in `_initial[i]` when `log_initial` gave one.
        self._set_log(self._blank(_INITIAL_CAPACITY, 0))
        self._k = 0
        self._start = np.zeros(0, dtype=np.int64)
        self._initial = self._blank(0)
        self._initial_bytes = self._initial.view(np.uint8).reshape(0, self._initial.itemsize)
        self._has_initial = np.zeros(0, dtype=bool)
        self._set_rows(0)
        self._open_ids = np.zeros(0, dtype=np.int64)
        self._open_ids_stale = False  # _open changed since _open_ids was sorted
        self._checked: tuple = (None,) * len(STEP_RECORD_NAMES)  # the arrays log_step last checked (held)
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
        self._start[instance] = self._k
        self._has_initial[instance] = False
        self._open_ids_stale = True

    def log_step(self, rows: StepRecord) -> None:
        """Append one control step for every instance with an open episode (one row per instance).

        Row k of an episode is control step k as the env reports it once the step is done: the force it applied
        during the step and what it read afterwards (see `StepRecord`). The rows are copied into the recorder's
        buffers: views into the env's own buffers are fine."""
        if not self._open:
            return
        values = rows.arrays()
        n = len(rows.state)
        if not all(map(operator.is_, values, self._checked)):  # the same arrays as last step: checked then
            rows.check(n)
            self._checked = values
        ids = self._sorted_open_ids()
        if ids[-1] >= n:
            raise ValueError(f"episode open on instance {int(ids[-1])} but log_step got {n} rows")
        if n > self._log.shape[1]:
            self._grow_instances(n)
        if self._k == len(self._log):
            self._make_room()
        row = self._log[self._k]
        self._fill(row if n == len(row) else row[:n], values)
        self._k += 1

    def log_initial(self, instances: np.ndarray, rows: StepRecord) -> None:
        """Row 0 of the episodes just begun on `instances` (`rows` has every instance's row, as for log_step):
        the state before any force, at t = 0 with zero force and reward, not successful and active whatever
        `rows` holds there, so the first applied force has the state it answered. Episodes whose row 0 is logged
        have T + 1 rows for T control steps."""
        ids = np.asarray(instances, dtype=np.int64)
        missing = [int(i) for i in ids
                   if int(i) not in self._open or self._start[i] != self._k or self._has_initial[i]]
        if missing:
            raise ValueError(f"log_initial needs freshly begun episodes; instance(s) {missing} have none")
        n = len(rows.state)
        rows.check(n)
        if len(self._rows) != n:
            self._set_rows(n)
        self._fill(self._rows, rows.arrays())
        for name in ("t", "force", "reward", "success"):
            self._rows[name] = 0
        self._rows["active"] = True
        self._initial_bytes[ids] = self._rows_bytes[ids]
        self._has_initial[ids] = True

    @staticmethod
    def _fill(records: np.ndarray, values: tuple[np.ndarray, ...]) -> None:
        """Write one step's rows (a StepRecord's arrays, in field order) into step records (one per instance)."""
        for name, value in zip(STEP_RECORD_NAMES, values):
            records[name] = value

    def end_episode(self, instance: int, success: bool, chi: float) -> None:
        """Write the episode open on `instance` (its steps, viewer messages, Metadata record) and flush."""
        self.end_episodes([instance], [success], [chi])

    def end_episodes(self, instances: Sequence[int] | np.ndarray, success: Sequence[bool] | np.ndarray,
                     chi: Sequence[float] | np.ndarray) -> None:
        """Write the episodes open on `instances` (ended in the same step, e.g.) and flush once: their steps share
        zstd chunk(s), followed by one Metadata record per episode, in the order given."""
        ids = [int(i) for i in instances]
        success, chi = [bool(x) for x in success], [float(x) for x in chi]
        if not len(ids) == len(success) == len(chi):
            raise ValueError(f"end_episodes: {len(ids)} instances, {len(success)} successes, {len(chi)} chi values")
        missing = [i for i in ids if i not in self._open]
        if missing:
            raise ValueError(f"no episode is open on instance {', '.join(map(str, missing))}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"end_episodes: an instance is given twice in {ids}")
        if not ids:
            return
        metas = [self._open.pop(i) for i in ids]
        self._open_ids_stale = True
        parts, lengths = [], []
        for i in ids:
            start, initial = int(self._start[i]), bool(self._has_initial[i])
            if initial:
                parts.append(self._initial_bytes[i : i + 1])
            parts.append(self._log_bytes[start : self._k, i])
            lengths.append(self._k - start + initial)
        # joined as raw bytes: concatenating packed records costs numpy a dtype promotion per part
        self._file.write_episodes(np.concatenate(parts), metas, ids, success, chi, lengths)
        self.episodes_written += len(ids)
        if not self._open:
            self._k = 0

    # ---- buffers -------------------------------------------------------------------------------------------
    def _sorted_open_ids(self) -> np.ndarray:
        """The instances with an open episode, sorted (re-sorted only after episodes begin or end)."""
        if self._open_ids_stale:
            self._open_ids = np.array(sorted(self._open), dtype=np.int64)
            self._open_ids_stale = False
        return self._open_ids

    def _set_rows(self, n: int) -> None:
        """The (n,) staging records of one step, and their raw bytes."""
        self._rows = self._blank(n)
        self._rows_bytes = self._rows.view(np.uint8).reshape(n, self._rows.itemsize)

    def _blank(self, *shape: int) -> np.ndarray:
        """Step records of `shape`, every constant byte (keys, lengths) in place."""
        return self._layout.template(int(np.prod(shape))).reshape(shape)

    def _grow_instances(self, n: int) -> None:
        """Widen the staging to at least `n` instances (doubling)."""
        width = self._log.shape[1]
        if n <= width:
            return
        width = max(n, 2 * width, _INITIAL_WIDTH)
        old_log, old_initial = self._log_bytes, self._initial_bytes
        self._set_log(self._blank(len(self._log), width))
        self._log_bytes[:, : old_log.shape[1]] = old_log  # raw bytes: packed records copy field by field
        self._initial = self._blank(width)
        self._initial_bytes = self._initial.view(np.uint8).reshape(width, self._initial.itemsize)
        self._initial_bytes[: len(old_initial)] = old_initial
        self._start = np.concatenate([self._start, np.zeros(width - len(self._start), np.int64)])
        self._has_initial = np.concatenate([self._has_initial, np.zeros(width - len(self._has_initial), bool)])

    def _make_room(self) -> None:
        """The staging is full: drop the rows before the oldest open episode, or double it if there are none."""
        oldest = int(self._start[self._sorted_open_ids()].min()) if self._open else self._k
        if oldest == 0:
            old = self._log_bytes
            self._set_log(self._blank(2 * len(self._log), self._log.shape[1]))
            self._log_bytes[: self._k] = old[: self._k]
            return
        live = self._k - oldest
        self._log_bytes[:live] = self._log_bytes[oldest : self._k].copy()
        self._start[self._sorted_open_ids()] -= oldest
        self._k = live

    def _set_log(self, log: np.ndarray) -> None:
        self._log = log
        self._log_bytes = log.view(np.uint8).reshape(*log.shape, log.itemsize)

    # ---- file ----------------------------------------------------------------------------------------------
    def sync(self) -> None:
        """Wait until every ended episode is written and flushed (the writer process works behind the caller)."""
        self._file.sync()

    def close(self) -> None:
        """Finish the file (summary and index); episodes still open are discarded. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._open.clear()
        self._file.close()
