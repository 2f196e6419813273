"""The recording's writer process: `EpisodeFile` in a child Python, fed through a pipe and a shared ring buffer.

Encoding the viewer topics and compressing chunks is most of a recording's cost; in a thread it still holds the
GIL the simulator loop needs, so it runs in a separate process (a fresh Python running `main`, not a fork of a
process that holds simulator threads). `WriterProcess` has EpisodeFile's interface: each call is one pickled
frame on the child's stdin; a batch's step records go through a ring buffer in shared memory (a memfd both
processes map), the frame saying where, so the recording process joins them straight into the ring (no pickling,
no pipe the size of a batch to wait on). The child writes a batch from the ring and answers one byte (`+`); the
ring and a bound on unanswered batches make the recording process wait once the child falls that far behind. `sync()` waits
until the child has written everything sent. Crash safety is EpisodeFile's: the child writes and flushes each
batch of episodes as it arrives; if the recording process dies, the child drains the pipe (the ring stays mapped
in the child) and finishes the file, and if both are killed, `flexbench dataset recover` keeps every episode the
child had written.
"""

from __future__ import annotations

import collections
import mmap
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from flexbench.recording.episode_file import EpisodeFile

RING_BYTES = 16 * 2**20  # the shared ring's first size (about ten 24-instance batches of 200 steps); it grows
MAX_PENDING = 1024  # batches sent and not yet answered (the child's answers must fit its stdout pipe)


class WriterProcess:
    """An EpisodeFile in a child process; raises OSError naming the file if the child fails."""

    def __init__(self, path: Path, run_record: dict[str, str], attachments: dict[str, bytes],
                 viewer_every: int) -> None:
        self.path = path
        open(path, "wb").close()  # an unwritable path fails here, as a plain OSError naming it
        self._fd = os.memfd_create("flexbench-recording", os.MFD_CLOEXEC)
        self._child = subprocess.Popen(
            [sys.executable, "-c", "import sys; from flexbench.recording.writer_process import main; sys.exit(main())"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=(self._fd,))
        self._pending: collections.deque[tuple[int, int]] = collections.deque()  # (start, end) of unanswered batches
        self._head = 0  # where the next batch goes
        self._send(("open", (str(path), run_record, attachments, viewer_every)))
        self._map(RING_BYTES)
        self.sync()  # the file exists with its run record before any episode is recorded

    def _map(self, size: int) -> None:
        """(Re)size the ring to `size` bytes (no batch in flight) and tell the child."""
        os.ftruncate(self._fd, size)
        self._ring = np.frombuffer(mmap.mmap(self._fd, size), np.uint8)
        self._head = 0
        self._send(("ring", (self._fd, size)))

    def _send(self, frame: tuple) -> None:
        try:
            pickle.dump(frame, self._child.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._child.stdin.flush()
        except (BrokenPipeError, OSError):
            raise self._ended() from None

    def _ended(self) -> OSError:
        return OSError(f"{self.path}: the recording's writer process ended (exit code {self._child.wait()})")

    def _answer(self) -> bytes:
        """The child's next answer byte; a `+` frees the oldest batch's part of the ring."""
        answer = self._child.stdout.read(1)
        if answer == b"+":
            self._pending.popleft()
        elif answer != b".":
            raise self._ended()
        return answer

    def _reserve(self, size: int) -> int:
        """Where in the ring a batch of `size` bytes goes, once the child has copied out what was there."""
        if size > len(self._ring):
            while self._pending:
                self._answer()
            self._map(max(size, 2 * len(self._ring)))
        start = self._head if self._head + size <= len(self._ring) else 0
        while self._pending and (len(self._pending) >= MAX_PENDING
                                 or any(s < start + size and start < e for s, e in self._pending)):
            self._answer()
        self._head = start + size
        self._pending.append((start, start + size))
        return start

    def write_episode_parts(self, parts: list[np.ndarray], *args) -> None:
        """EpisodeFile.write_episode_parts: the parts joined straight into the ring, the rest pickled."""
        rows, width = sum(len(p) for p in parts), parts[0].shape[1]
        start = self._reserve(rows * width)
        np.concatenate(parts, out=self._ring[start : start + rows * width].reshape(rows, width))
        self._send(("episodes", (start, (rows, width), *args)))

    def sync(self) -> None:
        """Return once the child has written and flushed everything sent so far."""
        self._send(("sync", ()))
        while self._answer() != b".":
            pass

    def close(self) -> None:
        """Finish the file and wait for the child."""
        try:
            self._send(("close", ()))
            self._child.stdin.close()
        finally:
            code = self._child.wait()
            os.close(self._fd)
        if code != 0:
            raise OSError(f"{self.path}: the recording's writer process failed (exit code {code})")


def main() -> int:
    """The child: frames from stdin until `close` (or the end of the pipe: the recording process died)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; the parent closes the file
    stream, reply = sys.stdin.buffer, sys.stdout.buffer
    file: EpisodeFile | None = None
    ring = np.zeros(0, np.uint8)
    try:
        while True:
            try:
                kind, args = pickle.load(stream)
            except EOFError:
                break
            if kind == "open":
                file = EpisodeFile(*args)
            elif kind == "ring":
                fd, size = args
                ring = np.frombuffer(mmap.mmap(fd, size), np.uint8)
            elif kind == "episodes":
                (start, shape), rest = args[:2], args[2:]
                file.write_episodes(ring[start : start + shape[0] * shape[1]].reshape(shape), *rest)
                reply.write(b"+")  # written: the recording process may reuse that part of the ring
                reply.flush()
            elif kind == "sync":
                reply.write(b".")
                reply.flush()
            else:
                break
        if file is not None:
            file.close()
    except Exception as exc:  # one line for the parent's stderr; the parent raises OSError with the exit code
        print(f"flexbench writer process: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0
