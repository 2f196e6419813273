"""Ctrl-C and `kill` during training: noted in a flag as well as raised, so none is lost.

Python raises a signal's KeyboardInterrupt at whatever bytecode the main thread runs next; when that is inside a
destructor or a garbage-collector callback the exception is printed as "ignored" and dropped, and training would go
on to the end. `install()` (the CLIs) makes SIGINT and SIGTERM set `requested` and raise; the training loop checks
the flag every iteration (`Trainer.should_stop`) and raises again, so the run checkpoints as interrupted either way.
"""

from __future__ import annotations

import signal
import threading

requested = threading.Event()


def _on_signal(signum: int, frame: object) -> None:
    requested.set()
    raise KeyboardInterrupt


def install() -> None:
    """SIGINT and SIGTERM: note the request, then raise KeyboardInterrupt (a `kill` checkpoints like Ctrl-C)."""
    requested.clear()
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
