"""results_raw.csv, schema v3: one tidy row per run x condition (profile, object, seed, backends, robot).

This module is the one definition of the schema (the README's "Results schema" section documents every column).
A row carries its `schema_version`; `write_results` merges rows into a file (a row with the same key replaces the
old one, so re-running an evaluation is idempotent); `read_results` checks every field and reads v1 and v2 files
too (v1 upgraded: profile `matched`, grasp mode `none`, every failure a timeout, the v2 metrics empty; v2: no
`fail_no_reachable_grasp`, which v2 counted under `fail_grasp_lost`), so older committed results still aggregate;
an upgraded row keeps its schema_version, in its own file and in a newer file it is merged into. Floats that do
not apply (a mean over successes when none succeeded) are written empty.
"""

import csv
import io
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from flexbench.runs import atomic_write_bytes

SCHEMA_VERSION = 3
RESULTS_FILE = "results_raw.csv"
FAILURE_REASONS = ("timeout", "no_reachable_grasp", "grasp_lost", "wrong_joint_type", "sim_error")
"""Why an episode failed: the step cap was reached unopened, no grasp proposal passed IK (robots: the handle is out
of the arm's reach at that placement), the grasp closed on nothing or slipped (robots), the estimated joint type
was wrong (estimation), the simulator refused the object or the step (a failed row, never a crash)."""


class ResultsError(ValueError):
    """A results file that does not follow the schema, as "FILE:LINE: field 'x': problem"."""


@dataclass(frozen=True)
class ResultRow:
    schema_version: int
    run_id: str
    date_utc: str
    method: str
    algo: str
    profile: str  # physics profile name: matched, randomized, native
    profile_version: int
    train_profile: str  # the profile the policy was trained under ("none" for untrained baselines)
    train_backend: str
    eval_backend: str
    robot: str
    grasp_mode: str
    object_id: str
    object_category: str
    joint_type: str
    split: str
    seed: int
    n_episodes: int
    n_success: int
    success_rate: float
    fail_timeout: int
    fail_no_reachable_grasp: int
    fail_grasp_lost: int
    fail_wrong_joint_type: int
    fail_sim_error: int
    step_cap: int
    return_mean: float
    ep_len_mean: float
    chi_mean: float
    steps_to_open_censored_mean: float  # failures count as step_cap
    steps_to_open_success_mean: float  # over successful episodes only; empty when none succeeded
    peak_force_mean: float  # N: per-episode peak |F|, averaged over episodes
    force_mean: float  # N: per-episode mean |F| over its steps, averaged over episodes
    work_mean: float  # J: per-episode sum of F . dx at the force point, averaged over episodes
    open_fraction_mean: float  # final (q - lower) / (upper - lower), averaged over episodes
    train_env_steps: int
    wall_time_s: float
    num_envs: int
    hardware: str
    flexbench_version: str
    git_commit: str
    sim_version: str
    config_hash: str

    def key(self) -> tuple:
        """What identifies a condition: a new row with the same key replaces the old one."""
        return (self.run_id, self.method, self.profile, self.train_backend, self.eval_backend, self.robot,
                self.grasp_mode, self.split, self.object_id, self.seed)


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(ResultRow))
_TYPES = {f.name: f.type for f in fields(ResultRow)}
COLUMNS_V2: tuple[str, ...] = tuple(c for c in COLUMNS if c != "fail_no_reachable_grasp")
COLUMNS_V1: tuple[str, ...] = (
    "schema_version", "run_id", "date_utc", "method", "algo", "train_backend", "eval_backend", "robot", "object_id",
    "object_category", "joint_type", "split", "seed", "n_episodes", "success_rate", "return_mean", "ep_len_mean",
    "train_env_steps", "wall_time_s", "num_envs", "hardware", "flexbench_version", "git_commit", "sim_version",
    "config_hash",
)
FRACTIONS = ("success_rate", "open_fraction_mean")


def format_value(value: object) -> str:
    """A field as written: floats round-trip exactly (repr), NaN (does not apply) is empty."""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def write_results(path: Path, rows: list[ResultRow]) -> Path:
    """Merge `rows` into the CSV at `path` (created with a header if missing), atomically."""
    path = Path(path)
    merged = {r.key(): r for r in (read_results(path) if path.exists() else [])}
    for r in rows:
        merged[r.key()] = r
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in merged.values():
        w.writerow([format_value(v) for v in asdict(r).values()])
    return atomic_write_bytes(buf.getvalue().encode(), path)


def read_results(path: Path) -> list[ResultRow]:
    """Every row of a results_raw.csv (v3, or v1 / v2 upgraded), type-checked; ResultsError names file, line,
    field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: cannot read ({exc})") from None
    reader = csv.reader(io.StringIO(text))
    header = tuple(next(reader, None) or ())
    headers = {COLUMNS_V1: (1, upgrade_v1), COLUMNS_V2: (2, upgrade_v2), COLUMNS: (SCHEMA_VERSION, dict)}
    if header not in headers:
        raise ResultsError(f"{path}:1: {_header_problem(header, next(reader, None))}")
    version, upgrade = headers[header]
    rows = []
    for line, values in enumerate(reader, start=2):
        if len(values) != len(header):
            raise ResultsError(f"{path}:{line}: expected {len(header)} fields, got {len(values)}")
        parsed = {c: _parse(path, line, c, v) for c, v in zip(header, values)}
        if not 1 <= parsed["schema_version"] <= version:  # type: ignore[operator]
            raise ResultsError(f"{path}:{line}: field 'schema_version': {parsed['schema_version']} under a v{version} "
                               f"header (expected 1 to {version}: a row upgraded from an older file keeps its version)")
        rows.append(ResultRow(**upgrade(parsed)))
    return rows


def _header_problem(header: tuple[str, ...], first_row: list[str] | None) -> str:
    """Why a header is no schema version's: the version its rows claim, or the columns it lacks."""
    if "schema_version" in header and first_row and len(first_row) == len(header):
        claimed = first_row[header.index("schema_version")]
        if claimed not in {str(v) for v in range(1, SCHEMA_VERSION + 1)}:
            return f"results schema v{claimed} is not readable by this flexbench (it reads v1 to v{SCHEMA_VERSION})"
    missing = [c for c in COLUMNS if c not in header]
    detail = f"missing column(s) {', '.join(missing)}" if missing else "columns out of order or extra"
    return f"header does not match schema v{SCHEMA_VERSION} ({detail})"


def upgrade_v2(v2: dict[str, object]) -> dict[str, object]:
    """A v2 row's fields as v3: `fail_no_reachable_grasp` 0, since v2 counted a trial with no reachable grasp under
    `fail_grasp_lost` (its schema_version, 2, says so)."""
    return {c: v2.get(c, 0) for c in COLUMNS}


def upgrade_v1(v1: dict[str, object]) -> dict[str, object]:
    """A v1 row's fields as v3: matched physics, no grasp, every failure a timeout at v1's fixed 200-step cap, the
    v2 metrics empty (not measured). The row keeps schema_version 1, so a reader sees where its numbers came from."""
    nan = float("nan")
    n = int(v1["n_episodes"])  # type: ignore[call-overload]
    successes = round(float(v1["success_rate"]) * n)  # type: ignore[arg-type]
    return {c: v1.get(c, nan) for c in COLUMNS} | {
        "profile": "matched", "profile_version": 1, "train_profile": "matched" if v1["train_backend"] != "none" else "none",
        "grasp_mode": "none", "n_success": successes, "fail_timeout": n - successes,
        "fail_no_reachable_grasp": 0, "fail_grasp_lost": 0,
        "fail_wrong_joint_type": 0, "fail_sim_error": 0, "step_cap": 200,
        "steps_to_open_censored_mean": v1["ep_len_mean"],  # v1 episodes ended at success or at the cap
    }


def _parse(path: Path, line: int, column: str, text: str) -> object:
    kind = _TYPES[column]
    try:
        if kind is int:
            return int(text)
        if kind is float:
            value = float(text) if text != "" else float("nan")
            if column in FRACTIONS and not (0.0 <= value <= 1.0 or math.isnan(value)):
                raise ValueError("outside [0, 1]")
            return value
    except ValueError as exc:
        raise ResultsError(f"{path}:{line}: field {column!r}: {text!r} is not a valid {kind.__name__} ({exc})") from None
    return text
