"""Leaderboards: aggregate tidy `results_raw.csv` rows over seeds into `leaderboard.csv`, Markdown and a PNG.

One raw row is one run x condition (DESIGN.md section 7). A leaderboard row is one (method, train backend, eval
backend, robot, category, split) group: the success rate of the category in each independent seed (a training run
of a trained method, over all its evaluation seeds and objects; an evaluation seed of an untrained baseline;
episode-weighted) is averaged over seeds, with the sample std and a Student-t 95 % interval. Output is
deterministic (sorted rows, fixed number formatting) so a leaderboard regenerates byte for byte from its raw rows.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Iterable, Sequence

GROUP_KEYS = ("method", "train_backend", "eval_backend", "robot", "object_category", "split")
REQUIRED_RAW = GROUP_KEYS + ("seed", "n_episodes", "success_rate")


class LeaderboardError(ValueError):
    """Raw results that cannot be aggregated (missing columns, bad numbers); the message names file and field."""


@dataclass(frozen=True)
class LeaderboardRow:
    method: str
    train_backend: str
    eval_backend: str
    robot: str
    object_category: str
    split: str
    n_seeds: int
    n_episodes_total: int
    success_mean: float
    success_std: float
    success_ci95_lo: float
    success_ci95_hi: float
    train_env_steps: float
    wall_time_s_mean: float
    hardware: str
    flexbench_version: str
    date_utc: str


def read_raw(paths: Sequence[Path]) -> list[dict[str, str]]:
    """Every row of every `results_raw.csv` under `paths` (files, or folders searched recursively)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files.extend(sorted(p.rglob("results_raw.csv")))
        elif p.is_file():
            files.append(p)
        else:
            raise LeaderboardError(f"{p}: no such file or folder")
    if not files:
        raise LeaderboardError(f"no results_raw.csv found under {', '.join(map(str, paths))}")
    rows: list[dict[str, str]] = []
    for f in files:
        with open(f, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            missing = [k for k in REQUIRED_RAW if k not in (reader.fieldnames or [])]
            if missing:
                raise LeaderboardError(f"{f}: missing column(s) {', '.join(missing)}")
            for line, row in enumerate(reader, start=2):
                for key in ("success_rate", "n_episodes"):
                    try:
                        float(row[key])
                    except (TypeError, ValueError):
                        raise LeaderboardError(f"{f}:{line}: field {key!r} must be a number, got {row[key]!r}") from None
                row["_source"] = f"{f}:{line}"
                rows.append(row)
    return rows


def independent_unit(row: dict[str, str]) -> str:
    """What one seed of the leaderboard is: a training run (its run_id) for a trained method, whose evaluation
    seeds and objects are averaged inside it; the evaluation seed for an untrained baseline (train backend none)."""
    return row["run_id"] if row["train_backend"] != "none" else f"seed {row['seed']}"


def t_quantile_975(dof: int) -> float:
    """Two-sided 95 % Student-t critical value for `dof` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _mean(values: Iterable[float]) -> float:
    v = [x for x in values if not math.isnan(x)]
    return sum(v) / len(v) if v else float("nan")


def _num(row: dict[str, str], key: str) -> float:
    try:
        return float(row.get(key, "") or "nan")
    except ValueError:
        return float("nan")


def aggregate(rows: Sequence[dict[str, str]]) -> list[LeaderboardRow]:
    """Group raw rows and aggregate success over seeds; sorted by the group keys."""
    groups: dict[tuple[str, ...], list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[tuple(r[k] for k in GROUP_KEYS)].append(r)
    out = []
    for key in sorted(groups):
        g = groups[key]
        per_seed: dict[str, list[tuple[float, float]]] = defaultdict(list)
        for r in g:
            per_seed[independent_unit(r)].append((float(r["success_rate"]), float(r["n_episodes"])))
        seed_success = []
        for pairs in per_seed.values():
            n = sum(w for _, w in pairs)
            seed_success.append(sum(s * w for s, w in pairs) / n if n > 0 else float("nan"))
        n_seeds = len(seed_success)
        mean = _mean(seed_success)
        if n_seeds > 1:
            std = math.sqrt(sum((s - mean) ** 2 for s in seed_success) / (n_seeds - 1))
            half = t_quantile_975(n_seeds - 1) * std / math.sqrt(n_seeds)
            lo, hi = max(0.0, mean - half), min(1.0, mean + half)
        else:
            std, lo, hi = float("nan"), float("nan"), float("nan")
        runs = {r.get("run_id", ""): r for r in g}
        out.append(
            LeaderboardRow(
                *key,
                n_seeds=n_seeds,
                n_episodes_total=int(sum(float(r["n_episodes"]) for r in g)),
                success_mean=mean,
                success_std=std,
                success_ci95_lo=lo,
                success_ci95_hi=hi,
                train_env_steps=_mean(_num(r, "train_env_steps") for r in runs.values()),
                wall_time_s_mean=_mean(_num(r, "wall_time_s") for r in runs.values()),
                hardware=";".join(sorted({r.get("hardware", "") for r in g})),
                flexbench_version=";".join(sorted({r.get("flexbench_version", "") for r in g})),
                date_utc=max(r.get("date_utc", "") for r in g),
            )
        )
    return out


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4f}"
    return str(value)


def write_csv(rows: Sequence[LeaderboardRow], path: Path) -> None:
    """Write `leaderboard.csv` with fixed formatting (4 decimals, empty for undefined)."""
    names = [f.name for f in fields(LeaderboardRow)]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for r in rows:
            d = asdict(r)
            w.writerow([_fmt(d[n]) for n in names])


def to_markdown(rows: Sequence[LeaderboardRow]) -> str:
    """A Markdown table: success mean +- std [95 % CI] per group."""
    head = "| method | train | eval | robot | category | split | seeds | success | 95 % CI |\n"
    head += "|---|---|---|---|---|---|---|---|---|\n"
    lines = []
    for r in rows:
        std = "" if math.isnan(r.success_std) else f" ± {r.success_std:.2f}"
        ci = "" if math.isnan(r.success_ci95_lo) else f"[{r.success_ci95_lo:.2f}, {r.success_ci95_hi:.2f}]"
        lines.append(
            f"| {r.method} | {r.train_backend} | {r.eval_backend} | {r.robot} | {r.object_category} | {r.split} "
            f"| {r.n_seeds} | {r.success_mean:.2f}{std} | {ci} |"
        )
    return head + "\n".join(lines) + "\n"


def matrix_over_categories(rows: Sequence[LeaderboardRow]) -> tuple[list[str], list[str], list[list[float]]]:
    """Train-backend x eval-backend matrix of success (mean over categories) of every trained method; row labels
    are "method: train backend". Baselines that are not trained (train backend "none") are left out."""
    cells: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in rows:
        if r.train_backend != "none":
            cells[(f"{r.method}: {r.train_backend}", r.eval_backend)].append(r.success_mean)
    train = sorted({k[0] for k in cells})
    evals = sorted({k[1] for k in cells})
    matrix = [[_mean(cells.get((t, e), [])) for e in evals] for t in train]
    return train, evals, matrix


def matrix_markdown(train: list[str], evals: list[str], matrix: list[list[float]]) -> str:
    """The transfer matrix as a Markdown table (rows: method and training backend; columns: evaluation backend)."""
    lines = ["| trained on \\ evaluated on | " + " | ".join(evals) + " |", "|---|" + "---|" * len(evals)]
    for label, cells in zip(train, matrix):
        lines.append(f"| {label} | " + " | ".join("" if math.isnan(v) else f"{v:.3f}" for v in cells) + " |")
    return "\n".join(lines) + "\n"


def _heatmap(ax, data, rows: list[str], cols: list[str]):
    """Draw a success heat map (0..1) with each cell's value written in it; returns the image for a colorbar."""
    import numpy as np

    im = ax.imshow(data, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    for i in range(len(rows)):
        for j in range(len(cols)):
            if not np.isnan(data[i, j]):
                ax.text(j, i, f"{data[i, j]:.2f}", ha="center", va="center", color="w" if data[i, j] < 0.6 else "k")
    return im


def plot_matrix(train: list[str], evals: list[str], matrix: list[list[float]], path: Path, title: str) -> None:
    """Save a heat map of a transfer matrix (rows: method and training backend, columns: evaluation backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(3.0 + 1.2 * len(evals), 1.2 + 0.45 * len(train)))
    im = _heatmap(ax, np.array(matrix, dtype=float), train, evals)
    ax.set_xlabel("evaluated on")
    ax.set_ylabel("trained on")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="success rate")
    fig.savefig(path, dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def plot_leaderboard(rows: Sequence[LeaderboardRow], path: Path) -> None:
    """One heat map per object category: success (mean over seeds) of each method and training backend (rows) on
    each evaluation backend (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cats = sorted({r.object_category for r in rows})
    series = sorted({(r.method, r.train_backend, r.robot) for r in rows})
    labels = [f"{m}: {t}" + ("" if robot in ("none", "") else f" ({robot})") for m, t, robot in series]
    evals = sorted({r.eval_backend for r in rows})
    cell = {(r.method, r.train_backend, r.robot, r.object_category, r.eval_backend): r.success_mean for r in rows}
    fig, axes = plt.subplots(1, len(cats), figsize=(1.5 + 2.6 * len(cats), 1.2 + 0.4 * len(series)), squeeze=False,
                             sharey=True)
    for ax, cat in zip(axes[0], cats):
        data = np.array([[cell.get((*s, cat, e), np.nan) for e in evals] for s in series], dtype=float)
        im = _heatmap(ax, data, labels, evals)
        ax.set_title(cat)
        ax.set_xlabel("evaluated on")
    fig.colorbar(im, ax=list(axes[0]), label="success rate (mean over seeds)")
    fig.savefig(path, dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def build(results: Sequence[Path], out: Path) -> list[LeaderboardRow]:
    """Read raw results, write leaderboard.csv/.md/.png and transfer_matrix.md/.png to `out`."""
    rows = aggregate(read_raw(results))
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "leaderboard.csv")
    (out / "leaderboard.md").write_text(to_markdown(rows), encoding="utf-8")
    plot_leaderboard(rows, out / "leaderboard.png")
    train, evals, matrix = matrix_over_categories(rows)
    if train:
        (out / "transfer_matrix.md").write_text(matrix_markdown(train, evals, matrix), encoding="utf-8")
        plot_matrix(train, evals, matrix, out / "transfer_matrix.png", "force-space success (mean over categories)")
    return rows
