"""Leaderboards: aggregate `results_raw.csv` rows (flexbench.evaluation.results) into leaderboard.csv, Markdown,
per-profile transfer matrices and PNGs.

A leaderboard row is one (profile, method, training profile, training backend, evaluation backend, robot, grasp
mode, category, split) group. Each metric is first averaged inside every independent seed of the group (a
training run of a trained method, over all its evaluation seeds and objects; an evaluation seed of an untrained
baseline), weighted by episodes (steps to open over successes: by successes), then averaged over seeds with a
Student-t 95 % interval. A transfer-matrix cell is a policy's success averaged over its joint type's categories, with
its interval over training runs; off the diagonal it also gives the paired difference from the same runs on their own
training backend, with its interval. Rows a robot executed (robot not "none") also give the robot tables: the FLEX
paper's Table II per backend, the robot transfer cube (a transfer matrix per robot) and the failure-reason breakdown;
the force-space transfer matrix holds force-space rows only. Output is deterministic (sorted rows, fixed
formatting), so a leaderboard regenerates byte for byte from its raw rows.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable, Iterable, Sequence

from flexbench.evaluation.results import FAILURE_REASONS, RESULTS_FILE, ResultRow, ResultsError, read_results

GROUP_KEYS = ("profile", "method", "train_profile", "train_backend", "eval_backend", "robot", "grasp_mode",
              "object_category", "split")
# metric -> (the raw row's value, its weight inside a seed); aggregated per seed, then over seeds with CI95
METRICS: dict[str, tuple[Callable[[ResultRow], float], Callable[[ResultRow], float]]] = {
    "success": (lambda r: r.success_rate, lambda r: r.n_episodes),
    "steps_to_open": (lambda r: r.steps_to_open_censored_mean, lambda r: r.n_episodes),
    "steps_to_open_success": (lambda r: r.steps_to_open_success_mean, lambda r: r.n_success),
    "chi": (lambda r: r.chi_mean, lambda r: r.n_episodes),
    "peak_force": (lambda r: r.peak_force_mean, lambda r: r.n_episodes),
    "mean_force": (lambda r: r.force_mean, lambda r: r.n_episodes),
    "work": (lambda r: r.work_mean, lambda r: r.n_episodes),
    "open_fraction": (lambda r: r.open_fraction_mean, lambda r: r.n_episodes),
}
BOUNDED = {"success": (0.0, 1.0), "open_fraction": (0.0, 1.0)}  # intervals clipped to what the metric can be


NO_ROBOT = "none"  # the robot field of a force-space row (no robot executes the policy)


class LeaderboardError(ValueError):
    """Raw results that cannot be aggregated (missing columns, bad numbers); the message names file and field."""


@dataclass(frozen=True)
class Estimate:
    """A mean over independent seeds with its sample std and Student-t 95 % interval (NaN with fewer than 2)."""

    mean: float
    std: float
    lo: float
    hi: float


@dataclass(frozen=True)
class LeaderboardRow:
    profile: str
    method: str
    train_profile: str
    train_backend: str
    eval_backend: str
    robot: str
    grasp_mode: str
    object_category: str
    split: str
    profile_version: str
    schema_versions: str  # the results schema versions of its rows, e.g. "3" or "2;3"
    n_seeds: int
    n_episodes_total: int
    n_success_total: int
    success_mean: float
    success_std: float
    success_ci95_lo: float
    success_ci95_hi: float
    steps_to_open_mean: float  # censored at the step cap
    steps_to_open_ci95_lo: float
    steps_to_open_ci95_hi: float
    steps_to_open_success_mean: float
    steps_to_open_success_ci95_lo: float
    steps_to_open_success_ci95_hi: float
    chi_mean: float
    chi_ci95_lo: float
    chi_ci95_hi: float
    peak_force_mean: float
    peak_force_ci95_lo: float
    peak_force_ci95_hi: float
    mean_force_mean: float
    mean_force_ci95_lo: float
    mean_force_ci95_hi: float
    work_mean: float
    work_ci95_lo: float
    work_ci95_hi: float
    open_fraction_mean: float
    open_fraction_ci95_lo: float
    open_fraction_ci95_hi: float
    fail_timeout: int
    fail_no_reachable_grasp: int
    fail_grasp_lost: int
    fail_wrong_joint_type: int
    fail_sim_error: int
    train_env_steps: float
    wall_time_s_mean: float
    hardware: str
    flexbench_version: str
    date_utc: str

    def estimate(self, metric: str) -> Estimate:
        std = self.success_std if metric == "success" else float("nan")
        d = asdict(self)
        return Estimate(d[f"{metric}_mean"], std, d[f"{metric}_ci95_lo"], d[f"{metric}_ci95_hi"])


def read_raw(paths: Sequence[Path]) -> list[ResultRow]:
    """Every row of every `results_raw.csv` under `paths` (files, or folders searched recursively)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files.extend(sorted(p.rglob(RESULTS_FILE)))
        elif p.is_file():
            files.append(p)
        else:
            raise LeaderboardError(f"{p}: no such file or folder")
    if not files:
        raise LeaderboardError(f"no {RESULTS_FILE} found under {', '.join(map(str, paths))}")
    rows: list[ResultRow] = []
    for f in files:
        try:
            rows.extend(read_results(f))
        except ResultsError as exc:
            raise LeaderboardError(str(exc)) from None
    return rows


def independent_unit(row: ResultRow) -> str:
    """What one seed of the leaderboard is: a training run (its run_id) for a trained method, whose evaluation
    seeds and objects are averaged inside it; the evaluation seed for an untrained baseline (train backend none)."""
    return row.run_id if row.train_backend != "none" else f"seed {row.seed}"


def t_quantile_975(dof: int) -> float:
    """Two-sided 95 % Student-t critical value for `dof` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def estimate(values: Sequence[float], bounds: tuple[float, float] | None = None) -> Estimate:
    """Mean, sample std and Student-t 95 % interval of the finite `values` (NaN where fewer than two)."""
    v = [x for x in values if not math.isnan(x)]
    if not v:
        return Estimate(*(float("nan"),) * 4)
    mean = sum(v) / len(v)
    if len(v) < 2:
        return Estimate(mean, float("nan"), float("nan"), float("nan"))
    std = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1))
    half = t_quantile_975(len(v) - 1) * std / math.sqrt(len(v))
    lo, hi = mean - half, mean + half
    if bounds is not None:
        lo, hi = max(bounds[0], lo), min(bounds[1], hi)
    return Estimate(mean, std, lo, hi)


def wilson(successes: int, n: int) -> Estimate:
    """A success rate over `n` independent episodes with its Wilson score 95 % interval (defined from one episode
    on, inside [0, 1]; std NaN); all NaN when n is 0."""
    if n <= 0:
        return Estimate(*(float("nan"),) * 4)
    from scipy.stats import norm

    z, p = float(norm.ppf(0.975)), successes / n
    centre, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    return Estimate(p, float("nan"), max(0.0, (centre - half) / scale), min(1.0, (centre + half) / scale))


def weighted_mean(pairs: Iterable[tuple[float, float]]) -> float:
    """The weighted mean of (value, weight) pairs whose value is defined; NaN when no weight remains."""
    num = den = 0.0
    for value, weight in pairs:
        if not math.isnan(value) and weight > 0:
            num, den = num + value * weight, den + weight
    return num / den if den > 0 else float("nan")


def per_seed(rows: Sequence[ResultRow], metric: str) -> dict[str, float]:
    """A metric's value in each independent seed of `rows` (episode- or success-weighted inside the seed)."""
    value, weight = METRICS[metric]
    units: dict[str, list[ResultRow]] = defaultdict(list)
    for r in rows:
        units[independent_unit(r)].append(r)
    return {u: weighted_mean((value(r), weight(r)) for r in g) for u, g in units.items()}


def _mean(values: Iterable[float]) -> float:
    v = [x for x in values if not math.isnan(x)]
    return sum(v) / len(v) if v else float("nan")


def aggregate(rows: Sequence[ResultRow]) -> list[LeaderboardRow]:
    """Group raw rows and aggregate every metric over seeds; sorted by the group keys."""
    groups: dict[tuple[str, ...], list[ResultRow]] = defaultdict(list)
    for r in rows:
        groups[tuple(getattr(r, k) for k in GROUP_KEYS)].append(r)
    out = []
    for key in sorted(groups):
        g = groups[key]
        stats: dict[str, float] = {}
        for metric in METRICS:
            e = estimate(list(per_seed(g, metric).values()), BOUNDED.get(metric))
            stats |= {f"{metric}_mean": e.mean, f"{metric}_ci95_lo": e.lo, f"{metric}_ci95_hi": e.hi}
            if metric == "success":
                stats["success_std"] = e.std
        runs = {r.run_id: r for r in g}
        out.append(LeaderboardRow(
            *key,
            profile_version=";".join(sorted({str(r.profile_version) for r in g})),
            schema_versions=";".join(sorted({str(r.schema_version) for r in g})),
            n_seeds=len({independent_unit(r) for r in g}),
            n_episodes_total=sum(r.n_episodes for r in g),
            n_success_total=sum(r.n_success for r in g),
            **stats,  # type: ignore[arg-type]
            **{f"fail_{reason}": sum(getattr(r, f"fail_{reason}") for r in g) for reason in FAILURE_REASONS},
            train_env_steps=_mean(float(r.train_env_steps) for r in runs.values()),
            wall_time_s_mean=_mean(r.wall_time_s for r in runs.values()),
            hardware=";".join(sorted({r.hardware for r in g})),
            flexbench_version=";".join(sorted({r.flexbench_version for r in g})),
            date_utc=max(r.date_utc for r in g),
        ))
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


def _interval(e: Estimate, digits: int) -> str:
    """'mean [lo, hi]' ('mean' alone without an interval, '' when undefined)."""
    if math.isnan(e.mean):
        return ""
    ci = "" if math.isnan(e.lo) else f" [{e.lo:.{digits}f}, {e.hi:.{digits}f}]"
    return f"{e.mean:.{digits}f}{ci}"


def _label(method: str, train_profile: str) -> str:
    """A method as the tables show it: trained ones say which profile they were trained under."""
    return method if train_profile in ("none", "") else f"{method} ({train_profile}-trained)"


def to_markdown(rows: Sequence[LeaderboardRow]) -> str:
    """A Markdown table per profile: success, steps to open (censored, and over successes) and chi, each with its
    95 % interval over seeds."""
    out = []
    for profile in sorted({r.profile for r in rows}):
        out.append(f"### profile: {profile}\n\n"
                   "| method | train | eval | robot | category | seeds | success [95 % CI] | steps to open [95 % CI] "
                   "| steps, successes only | chi [95 % CI] | work J |\n|---|---|---|---|---|---|---|---|---|---|---|")
        for r in (r for r in rows if r.profile == profile):
            out.append(f"| {_label(r.method, r.train_profile)} | {r.train_backend} | {r.eval_backend} | {r.robot} "
                       f"| {r.object_category} | {r.n_seeds} | {_interval(r.estimate('success'), 2)} "
                       f"| {_interval(r.estimate('steps_to_open'), 1)} | {_interval(r.estimate('steps_to_open_success'), 1)} "
                       f"| {_interval(r.estimate('chi'), 2)} | {_interval(r.estimate('work'), 2)} |")
        out.append("")
        pairs = separation(rows, profile)
        if pairs:
            apart = [p for p in pairs if p[4]]
            out.append(f"Separation on {profile}: {len(apart)} of {len(pairs)} (baseline, trained method, category, "
                       "evaluation backend) pairs have the baseline's 95 % interval wholly below the method's on "
                       "success or wholly above it on steps to open.")
            out += [f"- not separated: {b} vs {m} on {cat} ({ev})" for cat, ev, b, m, ok in pairs if not ok]
            out.append("")
    return "\n".join(out)


def separation(rows: Sequence[LeaderboardRow], profile: str, baselines: Sequence[str] = ("random", "constant")
               ) -> list[tuple[str, str, str, str, bool]]:
    """(category, eval backend, baseline, trained method, separated) for every pair on `profile`: separated when the
    baseline's success interval lies wholly below the method's, or its steps-to-open interval wholly above."""
    out = []
    on = [r for r in rows if r.profile == profile]
    for b in (r for r in on if r.method in baselines):
        for m in (r for r in on if r.train_backend != "none"):
            if (m.object_category, m.eval_backend, m.robot) != (b.object_category, b.eval_backend, b.robot):
                continue
            success = b.success_ci95_hi < m.success_ci95_lo
            steps = b.steps_to_open_ci95_lo > m.steps_to_open_ci95_hi
            out.append((b.object_category, b.eval_backend, b.method,
                        f"{_label(m.method, m.train_profile)}: {m.train_backend}", success or steps))
    return sorted(out)


@dataclass(frozen=True)
class MatrixCell:
    success: Estimate
    diff: Estimate | None  # paired difference from the diagonal (None on the diagonal or without one)
    n_episodes: int  # episodes behind the cell, over its training runs, categories and evaluation seeds


@dataclass(frozen=True)
class TransferMatrices:
    """Per profile: row labels (method and training backend), evaluation backends, cells."""

    profile: str
    rows: list[str]
    cols: list[str]
    cells: list[list[MatrixCell | None]]


def transfer_matrices(raw: Sequence[ResultRow]) -> list[TransferMatrices]:
    """Train-backend x eval-backend success of every trained method and joint type (mean over its categories), one
    matrix per profile; each cell with its interval over training runs and, off the diagonal, the paired
    difference from the same runs evaluated on their own training backend. Untrained baselines (train backend
    "none") are left out."""
    cats: dict[tuple[str, str, str], dict[tuple[str, str], list[ResultRow]]] = defaultdict(lambda: defaultdict(list))
    home_of: dict[str, str] = {}  # row label -> its training backend
    for r in raw:
        if r.train_backend != "none":
            label = f"{_label(r.method, r.train_profile)}, {r.joint_type}: {r.train_backend}"
            home_of[label] = r.train_backend
            cats[(r.profile, label, r.eval_backend)][(r.run_id, r.object_category)].append(r)
    by_cell: dict[tuple[str, str, str], dict[str, float]] = {}  # per cell: each training run's success
    episodes: dict[tuple[str, str, str], int] = {}
    for key, groups in cats.items():
        per_run: dict[str, list[float]] = defaultdict(list)
        for (run, _cat), g in sorted(groups.items()):
            per_run[run].append(weighted_mean((r.success_rate, r.n_episodes) for r in g))
        by_cell[key] = {run: _mean(v) for run, v in per_run.items()}
        episodes[key] = sum(r.n_episodes for g in groups.values() for r in g)
    out = []
    for profile in sorted({k[0] for k in by_cell}):
        labels = sorted({k[1] for k in by_cell if k[0] == profile})
        evals = sorted({k[2] for k in by_cell if k[0] == profile})
        cells: list[list[MatrixCell | None]] = []
        for label in labels:
            home = by_cell.get((profile, label, home_of[label]))
            row: list[MatrixCell | None] = []
            for ev in evals:
                runs = by_cell.get((profile, label, ev))
                if runs is None:
                    row.append(None)
                    continue
                diff = None
                if home is not None and ev != home_of[label]:
                    diff = estimate([runs[u] - home[u] for u in sorted(runs) if u in home])
                row.append(MatrixCell(estimate([runs[u] for u in sorted(runs)], (0.0, 1.0)), diff,
                                      episodes[(profile, label, ev)]))
            cells.append(row)
        out.append(TransferMatrices(profile, labels, evals, cells))
    return out


def _signed(e: Estimate) -> str:
    ci = "" if math.isnan(e.lo) else f" [{e.lo:+.3f}, {e.hi:+.3f}]"
    return f"{e.mean:+.3f}{ci}"


def matrices_markdown(matrices: Sequence[TransferMatrices], with_episodes: bool = False) -> str:
    """Every profile's transfer matrix as a Markdown table: success [95 % CI] (and its episode count when
    `with_episodes`), and off the diagonal the difference from the diagonal (delta [95 % CI])."""
    out = []
    for m in matrices:
        out += [f"**profile: {m.profile}**", "", "| trained on \\ evaluated on | " + " | ".join(m.cols) + " |",
                "|---|" + "---|" * len(m.cols)]
        for label, cells in zip(m.rows, m.cells):
            text = []
            for c in cells:
                if c is None:
                    text.append("")
                    continue
                cell = _interval(c.success, 3) + (f" (n {c.n_episodes})" if with_episodes else "")
                text.append(cell + (f" (Δ {_signed(c.diff)})" if c.diff is not None and not math.isnan(c.diff.mean) else ""))
            out.append(f"| {label} | " + " | ".join(text) + " |")
        out.append("")
    return "\n".join(out)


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


def _figure(grid: list[list[tuple[str, list[str], list[str], list[list[float]]]]], path: Path, label: str) -> None:
    """Save heat maps (title, row labels, column labels, values) on a grid: one list per grid row, whose panels
    share their row labels (written on the first panel only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n_cols = max(len(row) for row in grid)
    heights = [len(row[0][1]) + 2 for row in grid]
    fig, axes = plt.subplots(len(grid), n_cols, figsize=(3.0 + 2.4 * n_cols, 0.4 * sum(heights) + 0.5),
                             squeeze=False, gridspec_kw={"height_ratios": heights})
    im = None
    for r, row in enumerate(grid):
        for c in range(n_cols):
            ax = axes[r][c]
            if c >= len(row):
                ax.axis("off")
                continue
            title, rows, cols, values = row[c]
            im = _heatmap(ax, np.array(values, dtype=float).reshape(len(rows), len(cols)), rows, cols)
            ax.set_title(title)
            ax.set_xlabel("evaluated on")
            if c > 0:
                ax.tick_params(labelleft=False)
    fig.colorbar(im, ax=axes.ravel().tolist(), label=label)
    _save_figure(fig, path)


def _save_figure(fig, path: Path) -> None:
    """Save and close a figure, without the matplotlib version in the PNG, so it regenerates byte for byte."""
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def plot_matrices(matrices: Sequence[TransferMatrices], path: Path, heading: str = "") -> None:
    """One heat map per profile: success of each trained policy (rows) on each evaluation backend (columns); each
    panel's title starts with `heading` (the robot, for the robot transfer cube)."""
    nan = float("nan")
    _figure([[(f"{heading}profile: {m.profile}", m.rows, m.cols,
               [[c.success.mean if c is not None else nan for c in cells] for cells in m.cells])] for m in matrices],
            path, "success rate (mean over categories)")


def plot_leaderboard(rows: Sequence[LeaderboardRow], path: Path) -> None:
    """Heat maps, a row per profile and a column per category: success of each method and training backend
    (rows) on each evaluation backend (columns)."""
    grid = []
    evals = sorted({r.eval_backend for r in rows})
    for profile in sorted({r.profile for r in rows}):
        on = [r for r in rows if r.profile == profile]
        series = sorted({(_label(r.method, r.train_profile), r.train_backend, r.robot) for r in on})
        labels = [f"{m}: {t}" + ("" if robot in ("none", "") else f" ({robot})") for m, t, robot in series]
        cell = {(_label(r.method, r.train_profile), r.train_backend, r.robot, r.object_category, r.eval_backend):
                r.success_mean for r in on}
        grid.append([(f"{profile}: {cat}", labels, evals, [[cell.get((*s, cat, e), float("nan")) for e in evals]
                                                            for s in series])
                     for cat in sorted({r.object_category for r in on})])
    _figure(grid, path, "success rate (mean over seeds)")


def build(results: Sequence[Path], out: Path) -> list[LeaderboardRow]:
    """Read raw results, write leaderboard.csv (every row) and the force-space leaderboard.md/.png and
    transfer_matrix.md/.png to `out`, and the robot tables and plots (build_robot_tables) when robot rows are
    present (robot rows have their own tables: Table II, the cube, the failure breakdown)."""
    raw = read_raw(results)
    rows = aggregate(raw)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "leaderboard.csv")
    force_space = [r for r in rows if r.robot == NO_ROBOT]
    (out / "leaderboard.md").write_text(to_markdown(force_space), encoding="utf-8")
    plot_leaderboard(force_space, out / "leaderboard.png")
    matrices = transfer_matrices([r for r in raw if r.robot == NO_ROBOT])
    if matrices:
        (out / "transfer_matrix.md").write_text(matrices_markdown(matrices), encoding="utf-8")
        plot_matrices(matrices, out / "transfer_matrix.png")
    if any(r.robot != NO_ROBOT for r in raw):
        build_robot_tables(raw, rows, out)
    return rows


# ---- robot leaderboards: Table II per backend, the robot transfer cube, failure reasons -----------------------
# The only typed-in numbers of any leaderboard, shown in their own column and labelled as the paper's: FLEX's
# success across robots, as published (Fang et al., FLEX, Table II).
PAPER_SOURCE = "Fang et al., FLEX, Table II"
PAPER_TABLE_II: dict[tuple[str, str], float] = {
    ("panda", "cabinet"): 0.91, ("ur5e", "cabinet"): 0.82, ("kinova3", "cabinet"): 0.77,
    ("panda", "trashcan"): 0.88, ("ur5e", "trashcan"): 0.75, ("kinova3", "trashcan"): 0.79,
    ("panda", "microwave"): 0.67, ("ur5e", "microwave"): 0.53, ("kinova3", "microwave"): 0.55,
    ("panda", "dishwasher"): 0.64, ("ur5e", "dishwasher"): 0.62, ("kinova3", "dishwasher"): 0.59,
}
TABLE_II_BASELINES = ("random", "constant", "analytic")
_PAPER_ORDER = {"robot": ("panda", "ur5e", "kinova3"), "category": ("cabinet", "trashcan", "microwave", "dishwasher")}


def _paper_order(kind: str, name: str) -> tuple[int, str]:
    """Robots and categories in the paper's order, others after them by name."""
    order = _PAPER_ORDER[kind]
    return (order.index(name) if name in order else len(order), name)


def _with_episodes(e: Estimate, n_episodes: int) -> str:
    """'mean [lo, hi] (n N)': a success cell of the robot tables."""
    return f"{_interval(e, 2)} (n {n_episodes})"


TABLE_II_NOTE = ("Each cell: success over all its episodes (pooled over training runs or evaluation seeds, objects "
                 "and trials) with its Wilson score 95 % interval, and the episode count n.")
IN_REACH_NOTE = ("Each cell: success over the episodes whose handle the arm could reach (a grasp proposal passed IK; "
                 "pooled as in Table II) with its Wilson score 95 % interval, and how many of the cell's episodes "
                 "that is; '-' where none was in reach, or where its rows predate results schema v3, which "
                 "records reach. Trials out of reach are `no_reachable_grasp` in robot_failures.md.")


def _table2_cell(row: LeaderboardRow) -> str:
    """Success over every episode of a Table II cell."""
    return _with_episodes(wilson(row.n_success_total, row.n_episodes_total), row.n_episodes_total)


def _in_reach_cell(row: LeaderboardRow) -> str:
    """Success over the episodes of a cell that found a reachable grasp; rows older than schema v3 did not record
    reach (v2 counted a trial with no reachable grasp under grasp_lost), so such a cell has no rate."""
    if any(int(v) < 3 for v in row.schema_versions.split(";")):
        return f"- (reach not recorded: schema v{row.schema_versions} rows)"
    n = row.n_episodes_total - row.fail_no_reachable_grasp
    reached = f"(n {n} of {row.n_episodes_total})"
    return f"{_interval(wilson(row.n_success_total, n), 2)} {reached}" if n else f"- {reached}"


def table2_markdown(rows: Sequence[LeaderboardRow], title: str = "Table II", note: str = TABLE_II_NOTE,
                    cell_text: Callable[[LeaderboardRow], str] = _table2_cell) -> str:
    """The paper's Table II per profile, evaluation backend and grasp mode: robot x category success [Wilson 95 %
    interval] (n episodes) of every trained policy executed on the backend it was trained on, the random, constant
    and analytic baselines (a column each, empty where not run), and the paper's published FLEX number; `title`,
    `note` and `cell_text` make the same table of another success measure."""
    robot = [r for r in rows if r.robot != NO_ROBOT]
    out = [note, ""] if robot else []
    for profile, backend, grasp in sorted({(r.profile, r.eval_backend, r.grasp_mode) for r in robot}):
        on = [r for r in robot if (r.profile, r.eval_backend, r.grasp_mode) == (profile, backend, grasp)]
        trained = sorted({_label(r.method, r.train_profile) for r in on if r.train_backend == backend})
        columns = trained + list(TABLE_II_BASELINES)
        cell = {(r.robot, r.object_category, _label(r.method, r.train_profile)): r for r in on
                if r.train_backend in (backend, "none")}
        out += [f"### {title}: {backend}, profile {profile}, grasp mode {grasp}", "",
                "| robot | category | paper: FLEX (" + PAPER_SOURCE + ") | "
                + " | ".join(f"{c}, trained on {backend}" if c in trained else c for c in columns) + " |",
                "|---|---|---|" + "---|" * len(columns)]
        for rb, cat in sorted({(r.robot, r.object_category) for r in on},
                              key=lambda k: (_paper_order("robot", k[0]), _paper_order("category", k[1]))):
            paper = PAPER_TABLE_II.get((rb, cat))
            texts = [cell_text(c) if (c := cell.get((rb, cat, m))) else "" for m in columns]
            out.append(f"| {rb} | {cat} | {'' if paper is None else f'{paper:.2f}'} | " + " | ".join(texts) + " |")
        out.append("")
    return "\n".join(out)


def robot_transfer_cube(raw: Sequence[ResultRow]) -> dict[tuple[str, str], list[TransferMatrices]]:
    """Per (robot, grasp mode): the transfer matrices (one per profile) of force-space policies trained on backend
    A and executed by that robot on backend B, with intervals and paired differences from the diagonal."""
    keys = sorted({(r.robot, r.grasp_mode) for r in raw if r.robot != NO_ROBOT},
                  key=lambda k: (_paper_order("robot", k[0]), k[1]))
    return {k: transfer_matrices([r for r in raw if (r.robot, r.grasp_mode) == k]) for k in keys}


def cube_markdown(cube: dict[tuple[str, str], list[TransferMatrices]]) -> str:
    """The robot transfer cube as one Markdown section per robot and grasp mode."""
    return "\n".join(f"### robot: {robot}, grasp mode {grasp}\n\n{matrices_markdown(m, with_episodes=True)}"
                     for (robot, grasp), m in cube.items() if m)


def _file_part(name: str) -> str:
    """A name as part of a file name (grasp modes such as 'grasp+open0.4' carry a '+')."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in name)


@dataclass(frozen=True)
class FailureRow:
    """Episodes and their outcome counts of one (profile, method, robot, grasp mode, evaluation backend), summed
    over training backends, categories, objects and seeds."""

    profile: str
    method: str  # the table label: trained methods say their training profile
    robot: str
    grasp_mode: str
    eval_backend: str
    n_episodes: int
    n_success: int
    fail_timeout: int
    fail_no_reachable_grasp: int
    fail_grasp_lost: int
    fail_wrong_joint_type: int
    fail_sim_error: int


def failure_breakdown(raw: Sequence[ResultRow]) -> list[FailureRow]:
    """Where and why each simulator loses robot trials: outcome counts per profile, method, robot, grasp mode and
    evaluation backend, sorted."""
    groups: dict[tuple[str, ...], list[ResultRow]] = defaultdict(list)
    for r in raw:
        if r.robot != NO_ROBOT:
            groups[(r.profile, _label(r.method, r.train_profile), r.robot, r.grasp_mode, r.eval_backend)].append(r)
    return [FailureRow(*key, n_episodes=sum(r.n_episodes for r in g), n_success=sum(r.n_success for r in g),
                       **{f"fail_{reason}": sum(getattr(r, f"fail_{reason}") for r in g) for reason in FAILURE_REASONS})
            for key, g in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], _paper_order("robot", kv[0][2]),
                                                                  kv[0][3], kv[0][4]))]


def _outcome_fractions(f: FailureRow) -> list[float]:
    """Success and each failure reason as fractions of the row's episodes."""
    counts = [f.n_success] + [getattr(f, f"fail_{reason}") for reason in FAILURE_REASONS]
    return [c / f.n_episodes if f.n_episodes else float("nan") for c in counts]


def failures_markdown(failures: Sequence[FailureRow]) -> str:
    """The failure breakdown as one Markdown table: counts with their share of the episodes."""
    out = ["| profile | method | robot | grasp mode | backend | episodes | success | "
           + " | ".join(FAILURE_REASONS) + " |", "|---|---|---|---|---|---|---|" + "---|" * len(FAILURE_REASONS)]
    for f in failures:
        counts = [f.n_success] + [getattr(f, f"fail_{reason}") for reason in FAILURE_REASONS]
        shares = " | ".join(f"{c} ({share:.0%})" for c, share in zip(counts, _outcome_fractions(f)))
        out.append(f"| {f.profile} | {f.method} | {f.robot} | {f.grasp_mode} | {f.eval_backend} | {f.n_episodes} "
                   f"| {shares} |")
    return "\n".join(out) + "\n"


def write_failures_csv(failures: Sequence[FailureRow], path: Path) -> None:
    """The failure breakdown as CSV (counts only: shares follow from them)."""
    names = [f.name for f in fields(FailureRow)]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        w.writerows([_fmt(v) for v in asdict(f).values()] for f in failures)


def plot_failures(failures: Sequence[FailureRow], path: Path) -> None:
    """Stacked bars, a panel per robot and grasp mode and a row per profile: each (method, evaluation backend)
    bar splits its episodes into successes and each failure reason."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    profiles = sorted({f.profile for f in failures})
    panels = sorted({(f.robot, f.grasp_mode) for f in failures}, key=lambda k: (_paper_order("robot", k[0]), k[1]))
    width = max(len({(f.method, f.eval_backend) for f in failures if (f.robot, f.grasp_mode) == p}) for p in panels)
    fig, axes = plt.subplots(len(profiles), len(panels), squeeze=False, sharey=True,
                             figsize=(1.5 + (0.45 * width + 1.0) * len(panels), 4.2 * len(profiles)))
    names = ("success",) + FAILURE_REASONS
    colours = plt.get_cmap("tab10").colors
    for i, profile in enumerate(profiles):
        for j, (robot, grasp) in enumerate(panels):
            ax, on = axes[i][j], [f for f in failures if (f.profile, f.robot, f.grasp_mode) == (profile, robot, grasp)]
            bottom = [0.0] * len(on)
            for k, name in enumerate(names):
                share = [_outcome_fractions(f)[k] for f in on]
                ax.bar(range(len(on)), share, bottom=bottom, color=colours[k], label=name)
                bottom = [b + s for b, s in zip(bottom, share)]
            ax.set_xticks(range(len(on)), [f"{f.method}: {f.eval_backend}" for f in on], rotation=60, ha="right",
                          fontsize=7)
            ax.set_title(f"{profile}: {robot} ({grasp})")
            ax.set_ylim(0.0, 1.0)
    axes[0][0].set_ylabel("share of episodes")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    _save_figure(fig, path)


def build_robot_tables(raw: Sequence[ResultRow], rows: Sequence[LeaderboardRow], out: Path) -> None:
    """Write robot_table2.md, robot_in_reach.md (Table II over the trials in reach), robot_transfer_cube.md with a
    heat map per robot (robot_transfer_cube_<robot>_<grasp mode>.png), robot_failures.csv/.md/.png to `out`, from
    the robot rows of `raw` and their aggregate `rows`."""
    (out / "robot_table2.md").write_text(table2_markdown(rows), encoding="utf-8")
    (out / "robot_in_reach.md").write_text(table2_markdown(rows, "Success in reach", IN_REACH_NOTE, _in_reach_cell),
                                           encoding="utf-8")
    cube = robot_transfer_cube(raw)
    (out / "robot_transfer_cube.md").write_text(cube_markdown(cube), encoding="utf-8")
    for (robot, grasp), matrices in cube.items():
        if matrices:
            plot_matrices(matrices, out / f"robot_transfer_cube_{_file_part(robot)}_{_file_part(grasp)}.png",
                          f"{robot} ({grasp}), ")
    failures = failure_breakdown(raw)
    write_failures_csv(failures, out / "robot_failures.csv")
    (out / "robot_failures.md").write_text(failures_markdown(failures), encoding="utf-8")
    plot_failures(failures, out / "robot_failures.png")
