"""The recording's writer process: `EpisodeFile` in a child Python, fed through a pipe.

Encoding the viewer topics and compressing chunks is most of a recording's cost; in a thread it still holds the
GIL the simulator loop needs, so it runs in a separate process (a fresh Python running `main`, not a fork of a
process that holds simulator threads). `WriterProcess` has EpisodeFile's interface: each call is one pickled
frame on the child's stdin, whose pipe bounds what is in flight (a full pipe makes the recording process wait);
`sync()` waits until the child has written everything sent. Crash safety is EpisodeFile's: the child writes and
flushes each batch of episodes as it arrives; if the recording process dies, the child drains the pipe and
finishes the file, and if both are killed, `flexbench dataset recover` keeps every episode the child had written.
"""

from __future__ import annotations

import fcntl
import pickle
import signal
import subprocess
import sys
from pathlib import Path

from flexbench.recording.episode_file import EpisodeFile

PIPE_BYTES = 2**20  # the pipe's buffer, asked of the OS (Linux caps it at /proc/sys/fs/pipe-max-size)
_F_SETPIPE_SZ = 1031


class WriterProcess:
    """An EpisodeFile in a child process; raises OSError naming the file if the child fails."""

    def __init__(self, path: Path, run_record: dict[str, str], attachments: dict[str, bytes],
                 viewer_every: int) -> None:
        self.path = path
        open(path, "wb").close()  # an unwritable path fails here, as a plain OSError naming it
        self._child = subprocess.Popen(
            [sys.executable, "-c", "import sys; from flexbench.recording.writer_process import main; sys.exit(main())"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        try:
            fcntl.fcntl(self._child.stdin.fileno(), _F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass  # a smaller pipe only means the recording waits sooner
        self._send(("open", (str(path), run_record, attachments, viewer_every)))
        self.sync()  # the file exists with its run record before any episode is recorded

    def _send(self, frame: tuple) -> None:
        try:
            pickle.dump(frame, self._child.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._child.stdin.flush()
        except (BrokenPipeError, OSError):
            raise OSError(f"{self.path}: the recording's writer process ended (exit code {self._child.wait()})") \
                from None

    def write_episodes(self, *args) -> None:
        self._send(("episodes", args))

    def sync(self) -> None:
        """Return once the child has written and flushed everything sent so far."""
        self._send(("sync", ()))
        if self._child.stdout.read(1) != b".":
            raise OSError(f"{self.path}: the recording's writer process ended (exit code {self._child.wait()})")

    def close(self) -> None:
        """Finish the file and wait for the child."""
        try:
            self._send(("close", ()))
            self._child.stdin.close()
        finally:
            code = self._child.wait()
        if code != 0:
            raise OSError(f"{self.path}: the recording's writer process failed (exit code {code})")


def main() -> int:
    """The child: frames from stdin until `close` (or the end of the pipe: the recording process died)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; the parent closes the file
    stream, reply = sys.stdin.buffer, sys.stdout.buffer
    file: EpisodeFile | None = None
    try:
        while True:
            try:
                kind, args = pickle.load(stream)
            except EOFError:
                break
            if kind == "open":
                file = EpisodeFile(*args)
            elif kind == "episodes":
                file.write_episodes(*args)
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

