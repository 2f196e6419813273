"""Run folders: the run card, atomic checkpoints, the learning curve (CSV + PNG), and what describes a machine.

A run folder RUN/ holds run_card.json (resolved config, versions, seed, wall time, env steps, converged),
policy.pt (the deployable network's state_dict), checkpoint.pt (everything a resumed run needs), and
learning_curve.csv / learning_curve.png. Every file is written to a temporary name and renamed into place, so a run
killed at any instant leaves the previous complete version behind.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_FILE = "checkpoint.pt"
CURVE_CSV = "learning_curve.csv"
CURVE_PNG = "learning_curve.png"
CURVE_FIELDS = ("wall_s", "env_steps", "episodes", "updates", "chi", "success", "return", "ep_len", "stage",
                "yaw_lo", "yaw_hi", "steps_per_s")


class RunError(RuntimeError):
    """A run folder that cannot be created, resumed or read, as one readable line."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def atomic_write_bytes(data: bytes, path: Path) -> Path:
    """Write `data` to `path` through a temporary file in the same folder, fsync'd, then renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_torch_save(obj: Any, path: Path) -> Path:
    """torch.save `obj` atomically; numpy arrays are stored as tensors so `weights_only=True` can read it back."""
    buf = io.BytesIO()
    torch.save(to_tensors(obj), buf)
    return atomic_write_bytes(buf.getvalue(), path)


def to_tensors(obj: Any) -> Any:
    """`obj` with every numpy array (and numpy scalar) replaced by a tensor (or a Python number)."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(obj))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {k: to_tensors(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_tensors(v) for v in obj)
    return obj


def git_commit() -> str:
    """The commit of the flexbench source tree, or '' when it is not a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else platform.processor()."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"


def hardware() -> str:
    """A one-line description of this machine: platform, CPU model and count, torch threads."""
    return (f"{platform.system()} {platform.machine()}, {cpu_model()}, {os.cpu_count()} CPUs, "
            f"torch threads {torch.get_num_threads()}")


def versions() -> dict[str, str]:
    """Versions of flexbench and the libraries a run depends on."""
    import gymnasium

    import flexbench

    return {"flexbench": flexbench.__version__, "python": platform.python_version(), "numpy": np.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__, "git_commit": git_commit()}


@dataclass
class LearningCurve:
    """Rows of training progress, one every `every_s` seconds; written as CSV and drawn as a PNG."""

    rows: list[dict[str, float]] = field(default_factory=list)

    def append(self, row: dict[str, float]) -> None:
        self.rows.append({k: float(row[k]) for k in CURVE_FIELDS})

    def write_csv(self, path: Path) -> Path:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({k: f"{v:.6g}" for k, v in r.items()})
        return atomic_write_bytes(buf.getvalue().encode(), path)

    def write_png(self, path: Path, title: str) -> Path:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        steps = [r["env_steps"] for r in self.rows]
        fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
        ax.plot(steps, [r["chi"] for r in self.rows], label="chi (last 100 episodes)")
        ax.plot(steps, [r["success"] for r in self.rows], label="success (last 100 episodes)")
        ax.axhline(0.75, color="grey", linestyle=":", linewidth=1, label="chi 0.75")
        stage_steps = [b["env_steps"] for a, b in zip(self.rows, self.rows[1:]) if b["stage"] != a["stage"]]
        for s in stage_steps:
            ax.axvline(s, color="tab:red", alpha=0.3, linewidth=1)
        ax.set_xlabel("env steps")
        ax.set_ylim(-1.05, 1.05)
        ax.set_title(title)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        return atomic_write_bytes(buf.getvalue(), path)


def write_card(run_dir: Path, card: dict[str, Any]) -> Path:
    from flexbench.learn.policy import CARD_FILE

    return atomic_write_bytes((json.dumps(card, indent=2, sort_keys=True) + "\n").encode(), Path(run_dir) / CARD_FILE)


def read_card(run_dir: Path) -> dict[str, Any]:
    from flexbench.learn.policy import CARD_FILE

    path = Path(run_dir) / CARD_FILE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RunError(f"{path}: no run card (is {run_dir} a training run folder?)") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"{path}: unreadable run card ({exc})") from None


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """The training state saved in RUN/checkpoint.pt (tensors and plain Python values only)."""
    path = Path(run_dir) / CHECKPOINT_FILE
    if not path.is_file():
        raise RunError(f"{path}: no checkpoint to resume from")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # an untrusted or damaged file: one line, no traceback
        raise RunError(f"{path}: unreadable checkpoint ({type(exc).__name__}: {exc})") from None
