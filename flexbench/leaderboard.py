"""Leaderboards: aggregate tidy `results_raw.csv` rows over seeds into `leaderboard.csv`, Markdown and a PNG.

One raw row is one run x condition (DESIGN.md section 7). A leaderboard row is one (method, train backend, eval
backend, robot, category, split) group: the per-seed success rate of the category (the mean over its objects,
weighted by episodes) is averaged over seeds, with the sample std and a Student-t 95 % interval. Output is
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
            per_seed[r["seed"]].append((float(r["success_rate"]), float(r["n_episodes"])))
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


def plot_matrix(train: list[str], evals: list[str], matrix: list[list[float]], path: Path, title: str) -> None:
    """Save a heat map of a transfer matrix (rows: training backend, columns: evaluation backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    data = np.array(matrix, dtype=float)
    fig, ax = plt.subplots(figsize=(1.8 + 1.4 * len(evals), 1.4 + 1.0 * len(train)))
    im = ax.imshow(data, vmin=0.0, vmax=1.0, cmap="viridis")
    ax.set_xticks(range(len(evals)), evals)
    ax.set_yticks(range(len(train)), train)
    ax.set_xlabel("evaluated on")
    ax.set_ylabel("trained on")
    for i in range(len(train)):
        for j in range(len(evals)):
            if not np.isnan(data[i, j]):
                ax.text(j, i, f"{data[i, j]:.2f}", ha="center", va="center", color="w" if data[i, j] < 0.6 else "k")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata={"Software": None})
    plt.close(fig)


def plot_leaderboard(rows: Sequence[LeaderboardRow], path: Path) -> None:
    """Bar chart of success per category with 95 % intervals, one bar per (method, train -> eval)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cats = sorted({r.object_category for r in rows})
    series = sorted({(r.method, r.train_backend, r.eval_backend, r.robot) for r in rows})
    width = 0.8 / max(1, len(series))
    fig, ax = plt.subplots(figsize=(2.0 + 1.6 * len(cats), 4.0))
    for k, s in enumerate(series):
        means, errs = [], [[], []]
        for c in cats:
            match = [r for r in rows if (r.method, r.train_backend, r.eval_backend, r.robot) == s and r.object_category == c]
            m = match[0].success_mean if match else float("nan")
            lo = match[0].success_ci95_lo if match else float("nan")
            hi = match[0].success_ci95_hi if match else float("nan")
            means.append(m)
            errs[0].append(0.0 if math.isnan(lo) else m - lo)
            errs[1].append(0.0 if math.isnan(hi) else hi - m)
        x = np.arange(len(cats)) + (k - (len(series) - 1) / 2) * width
        label = f"{s[0]}: {s[1]}→{s[2]}" + ("" if s[3] in ("none", "") else f" ({s[3]})")
        ax.bar(x, means, width, yerr=errs, capsize=2, label=label)
    ax.set_xticks(range(len(cats)), cats)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=6, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata={"Software": None})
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
