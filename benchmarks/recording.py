"""Cost of MCAP recording: force-space env steps/s with and without a McapRecorder, per backend.

    .venv/bin/python benchmarks/recording.py [--backends mujoco,sapien,pybullet] [--num-envs 24] [--rounds 15]
                                             [--block 4] [--viewer-every 4]

Per backend: the env (N slots, one prismatic test object each, random forces, 200-step episodes that all end
together) runs segments of one episode per slot without a recorder, with a recorder that ignores every call (the
env's own share of recording: building the rows it passes) and with one McapRecorder (its default writer
process), cycling the three for `--rounds` rounds, so that all three see the same load from the rest of the
machine; the overhead is the median of the per-round ratios (a shared machine's speed drifts by tens of percent
within a minute). Each round runs a block of consecutive segments of each kind, as a long recording does (the
writer encodes one batch while the env steps the next): at least `--block` segments and at least
`--block-seconds` of stepping, so that the writer's lag when a block ends (its work on the block's last batch,
which a long recording pays once, at close) weighs on a block as it would on a recording of that length. A recorded
block's time runs until the writer has written every episode of it (`sync`), so none of its work spills into the
next block (a plain segment that followed a recorded one paid for the writer's last batch: that made MuJoCo's
overhead read low), and the file's close is shared out over the recorded segments. Prints slot-steps/s, the
recording overhead in wall time (target <= 10 % of step time) and the env's share of it, the CPU time of the
recording process (plain and recorded segments) and of its writer process per slot-step, the writer's lag
at a block's end and the per-file costs a recording pays once (opening: the writer process's start; closing), the
recorder's own wall cost per slot-step (the same rows replayed into a recorder with no env, in 200-step and in
10-step episodes), MB written per 1000 slot-steps, and the time and ratio of zstd at level 1 against the level the
writer uses. Exit code 0 when every overhead is within the target, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zstandard
from rich.console import Console
from rich.table import Table

from flexbench.backends import BackendError, load_backend
from flexbench.baselines import RandomPolicy
from flexbench.envs.force_space import EnvConfig, ForceSpaceEnv
from flexbench.objects.splits import SplitError, load_split_objects
from flexbench.recording import McapRecorder
from flexbench.records import StepRecord
from flexbench.recording.recorder import VIEWER_EVERY
from flexbench.recording.writer import COMPRESSION_LEVEL

TARGET = 0.10


class NullRecorder:
    """Takes the env's recorder calls and does nothing: what the env itself spends on recording."""

    def begin_episode(self, instance, meta) -> None: ...

    def log_initial(self, instances, rows) -> None: ...

    def log_step(self, rows) -> None: ...

    def end_episodes(self, instances, success, chi) -> None: ...


class RowCapture(NullRecorder):
    """Keeps copies of the rows the env logs, to replay them into a recorder alone."""

    def __init__(self) -> None:
        self.rows: list[StepRecord] = []

    def log_step(self, rows) -> None:
        self.rows.append(StepRecord(**{name: np.array(value) for name, value in vars(rows).items()}))


@dataclass
class Interleaved:
    """What `interleaved` measured: seconds per segment of each kind (one per round), CPU seconds per kind and of
    the writer process, the segments per block, the writer's lag at each recorded block's end (s), the recorder's
    open and close (s), and the rows of one untimed segment, for `replay`."""

    times: dict[str, list[float]]
    cpu: dict[str, float]
    block: int
    lag: list[float]
    open_s: float
    close_s: float
    rows: list[StepRecord]


def interleaved(env: ForceSpaceEnv, rounds: int, block: int, block_seconds: float, seed: int, path: Path,
                viewer_every: int) -> Interleaved:
    """Cycle blocks of plain -> NullRecorder -> McapRecorder segments (each one whole episode in every slot, all
    slots ending together) `rounds` times so that the three see the same machine load. A block is at least `block`
    segments and `block_seconds` of plain stepping (timed on one untimed segment first); a recorded block lasts
    until the writer has written its episodes, and the file's close (remaining viewer batch, summary, the writer
    process's exit) is shared out over the recorded segments."""
    policy = RandomPolicy(env.config.max_force, rng=np.random.default_rng(seed))
    everyone = np.ones(env.num_envs, dtype=bool)

    def episode() -> None:
        env.reset_slots(everyone)
        while True:
            _, _, terminated, truncated = env.step(policy.act(env.world_state))
            if (terminated | truncated).all():
                return

    def segment(sink, kind: str, count: int = 1) -> float:
        """Seconds per segment of `count` consecutive segments into `sink`."""
        env.recorder = sink
        start, cpu_start = time.perf_counter(), time.process_time()
        for _ in range(count):
            episode()
        if sink is recorder:
            synced = time.perf_counter()
            recorder.sync()
            lag.append(time.perf_counter() - synced)
        cpu[kind] += time.process_time() - cpu_start
        return (time.perf_counter() - start) / count

    env.recorder = None
    env.reset(seed=seed)
    cpu: dict[str, float] = {kind: 0.0 for kind in ("plain", "null", "mcap", "capture", "writer")}
    lag: list[float] = []
    recorder: McapRecorder | None = None
    capture = RowCapture()
    block = max(block, math.ceil(block_seconds / segment(capture, "capture")))
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    recorder = McapRecorder(path, {}, viewer_every=viewer_every)  # starts the writer process
    open_s = time.perf_counter() - start
    sinks = {"plain": None, "null": NullRecorder(), "mcap": recorder}
    times: dict[str, list[float]] = {kind: [] for kind in sinks}
    for _ in range(rounds):
        for kind, sink in sinks.items():
            times[kind].append(segment(sink, kind, block))
    env.recorder = None
    start, cpu_start = time.perf_counter(), time.process_time()
    recorder.close()  # reaps the writer process: its CPU time shows in RUSAGE_CHILDREN
    close_s = time.perf_counter() - start
    cpu["mcap"] += time.process_time() - cpu_start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu["writer"] = after.ru_utime + after.ru_stime - children.ru_utime - children.ru_stime
    times["mcap"] = [t + close_s / (rounds * block) for t in times["mcap"]]
    return Interleaved(times, cpu, block, lag, open_s, close_s, capture.rows)


def replay(rows: list, num_envs: int, path: Path, viewer_every: int, episode_steps: int) -> float:
    """Seconds a recorder alone takes for the same rows, every slot running episodes of `episode_steps` steps, all
    its work in this process (no writer process: the whole cost of recording, in one place)."""
    from flexbench.recording import EpisodeMeta

    with McapRecorder(path, {}, viewer_every=viewer_every, writer_process=False) as rec:
        start = time.perf_counter()
        index = 0
        for k, row in enumerate(rows):
            if k % episode_steps == 0:
                for s in range(num_envs):
                    rec.begin_episode(s, EpisodeMeta(index, 0, "replay", "-", "-", "-", "prismatic"))
                    index += 1
            rec.log_step(row)
            if k % episode_steps == episode_steps - 1 or k == len(rows) - 1:
                rec.end_episodes(np.arange(num_envs), np.zeros(num_envs, bool), np.zeros(num_envs))
        rec.close()
        return time.perf_counter() - start


def compression(path: Path, levels: tuple[int, ...], steps: int) -> list[tuple[int, float, float]]:
    """(level, seconds per step, compressed/uncompressed) of recompressing every chunk of a recording."""
    from mcap.records import Chunk

    from flexbench.recording.reader import McapFile, chunk_payload, parse_record

    with McapFile(path) as file:
        payloads = []
        for index in file.summary.chunk_indexes:
            body = file._read_record(index.chunk_start_offset, 0x06)
            payloads.append(chunk_payload(path, parse_record(path, Chunk, body, index.chunk_start_offset), 0))
    out = []
    for level in levels:
        compressor = zstandard.ZstdCompressor(level=level)
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            size = sum(len(compressor.compress(p)) for p in payloads)
            best = min(best, time.perf_counter() - start)
        out.append((level, best / steps, size / sum(len(p) for p in payloads)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--backends", default="mujoco,sapien,pybullet")
    parser.add_argument("--num-envs", type=int, default=24)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--block", type=int, default=4, help="at least this many consecutive segments of each kind "
                                                             "per round")
    parser.add_argument("--block-seconds", type=float, default=2.0,
                        help="... and at least this many seconds of plain stepping per block")
    parser.add_argument("--viewer-every", type=int, default=VIEWER_EVERY)
    args = parser.parse_args()
    console = Console(width=170)
    try:
        objects = [o for o in load_split_objects("default", "test") if o.joint_type == "prismatic"]
        for name in args.backends.split(","):
            load_backend(name)
    except (BackendError, SplitError) as exc:
        console.print(f"[red]{exc}")
        return 2
    table = Table("backend", "slots", "block", "steps/s plain", "steps/s recording", "overhead", "of which env calls",
                  "CPU us/step plain", "recording", "writer process", "writer lag at block end ms",
                  "per file: open ms", "close ms", "recorder us/step (200-step ep.)", "(10-step ep.)",
                  "MB / 1000 steps",
                  title=f"recording cost (viewer_every={args.viewer_every}; medians of {args.rounds} interleaved blocks "
                        f"of 200-step episodes)")
    worst = 0.0
    levels = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.backends.split(","):
            config = EnvConfig(joint="prismatic", num_envs=args.num_envs, frame="world", terminate_on_success=False)
            slots = [[s % len(objects)] for s in range(args.num_envs)]
            env = ForceSpaceEnv(objects, config, name, slot_objects=slots, seed=0)
            path = Path(tmp) / f"{name}.mcap"
            try:
                run = interleaved(env, args.rounds, args.block, args.block_seconds, 0, path, args.viewer_every)
            finally:
                env.close()
            rows, cpu = run.rows, run.cpu
            slot_steps = len(rows) * args.num_envs  # per segment
            plain, null, recorded = (np.array(run.times[k]) for k in ("plain", "null", "mcap"))
            alone = {length: min(replay(rows, args.num_envs, Path(tmp) / "replay.mcap", args.viewer_every, length)
                                 for _ in range(5)) / slot_steps for length in (200, 10)}
            if not levels:
                replay(rows, args.num_envs, Path(tmp) / "levels.mcap", args.viewer_every, 200)
                levels = compression(Path(tmp) / "levels.mcap", (1, COMPRESSION_LEVEL), slot_steps)
            overhead = float(np.median(recorded / plain)) - 1.0
            worst = max(worst, overhead)
            recorded_steps = args.rounds * run.block * slot_steps
            per_step = 1e6 / recorded_steps
            table.add_row(name, str(args.num_envs), str(run.block), f"{slot_steps / np.median(plain):,.0f}",
                          f"{slot_steps / np.median(recorded):,.0f}", f"{overhead:+.1%}",
                          f"{float(np.median(null / plain)) - 1.0:+.1%}", f"{cpu['plain'] * per_step:.2f}",
                          f"{cpu['mcap'] * per_step:.2f}", f"{cpu['writer'] * per_step:.2f}",
                          f"{np.median(run.lag) * 1e3:.1f}", f"{run.open_s * 1e3:.0f}", f"{run.close_s * 1e3:.0f}",
                          f"{alone[200] * 1e6:.2f}", f"{alone[10] * 1e6:.2f}",
                          f"{path.stat().st_size / 2**20 / recorded_steps * 1000:.3f}")
    console.print(table)
    for level, seconds, ratio in levels:
        console.print(f"zstd level {level:>2}: {seconds * 1e6:.2f} us per step to compress, {ratio:.3f} of the bytes")
    console.print(f"target: recording overhead <= {TARGET:.0%} of step time")
    return 0 if worst <= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
