"""`flexbench sweep SWEEP.yaml`: a grid of cells (method x training backend x evaluation backends x joint x profile x
seed x trials ...), each trained, evaluated and optionally recorded into its own folder, on a local process pool or
on Ray, resumable, merged into one results_raw.csv.

SWEEP.yaml holds `cells:`, a mapping of Cell fields, each one value or a list of values (a grid axis; the grid is
their product), or a list of such grids (their cells in turn), and optionally `out:` (the sweep folder, relative
to the file). `eval_backends` is a list of backends (one value: every cell evaluates on all of them) or a list of
such lists (an axis). A method is `td3` or `ppo` (trained, then
evaluated) or a baseline policy (`analytic`, `random`, `constant`, `module:callable`: evaluated only, so its
`train_backend` is `none` and cells that differ only there are one cell). `robot` is `none` (force space) or a
robot of flexbench.robots.ROBOTS, whose cells are evaluated through the robot executor (flexbench.execution,
grasp mode, the cell's profile; `record` writes the robot episodes, flexbench.execution.recording).
`train_profile` is the physics a trained method learns under (empty: the cell's `profile`), so a policy trained
under matched physics can be executed under another. For example:

    out: runs/study
    cells:
      method: [td3, analytic]
      train_backend: [mujoco, sapien]
      eval_backends: [mujoco, sapien, pybullet]
      joint: [prismatic, revolute]
      seed: [0, 1, 2]
      trials: 10

Each cell has a deterministic id (readable fields and a hash of every field) and writes OUT/cells/<id>/: its
results_raw.csv and cell.json, written last. A trained cell's training run (run card, policy, checkpoints) is
OUT/training/<training id>/, shared by every cell with the same training fields (Cell.training: the same policy
executed by three robots or under three profiles is trained once). A re-run skips every cell whose cell.json
says done, resumes an interrupted training run from its checkpoint, and merges every done cell's rows into
OUT/results_raw.csv (in grid order). A failed attempt is retried once; what still
fails is listed in a failure table and the other cells finish.

Workers: a local pool runs each attempt in a fresh process (a crash, even of a simulator, fails only its cell),
as many at a time as their `cpus` fit in `workers` CPUs; Ray runs the same `run_cell` as tasks with `num_cpus`
per cell, on a local Ray started for the run or on an existing cluster (`ray_address`). Every cell sets its own
torch threads (`cpus`) and one BLAS thread, so the same cell gives the same rows wherever it runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import multiprocessing
import multiprocessing.connection
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import yaml

from flexbench.runs import git_commit, is_finished

TRAINED_METHODS = ("td3", "ppo")
CELL_FILE = "cell.json"
ERROR_FILE = "error.txt"
DONE = "done"
ATTEMPTS = 2  # one retry
# Environment of every cell's process: one BLAS/OpenMP thread (torch threads are the cell's `cpus`).
CELL_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class SweepError(ValueError):
    """A sweep file, cell field or Ray address that cannot be used, as one line naming what and where."""


@dataclass(frozen=True)
class Cell:
    """One point of the grid: what is trained, how it is evaluated, and the resources it gets."""

    method: str = "td3"
    train_backend: str = "mujoco"
    eval_backends: tuple[str, ...] = ("mujoco",)
    joint: str = "prismatic"
    profile: str = "matched"
    train_profile: str = ""  # the physics a trained method learns under; "": the cell's profile
    seed: int = 0
    trials: int = 10
    eval_seeds: int = 1
    frame: str = "axis"
    episode_steps: int = 200
    num_envs: int = 24
    max_train_steps: int = 400_000
    max_train_time_s: float = 0.0  # 0: stop on convergence or max_train_steps only (deterministic)
    manifest: str = "default"
    train_split: str = "train"
    test_split: str = "test"
    record: bool = False
    robot: str = "none"  # none: force space; else a robot of flexbench.robots.ROBOTS, through flexbench.execution
    cpus: int = 1

    @property
    def trained(self) -> bool:
        return self.method in TRAINED_METHODS

    @property
    def training(self) -> dict[str, Any]:
        """The fields its training run depends on: cells that agree on them share one training run."""
        names = ("method", "train_backend", "joint", "seed", "frame", "episode_steps", "num_envs", "max_train_steps",
                 "max_train_time_s", "manifest", "train_split", "cpus")
        return {**{n: getattr(self, n) for n in names}, "train_profile": self.train_profile or self.profile}

    @property
    def training_id(self) -> str:
        """The shared training run's folder name: readable fields, then 10 hex digits of the training fields' hash."""
        t = self.training
        digest = hashlib.sha256(json.dumps(t, sort_keys=True).encode()).hexdigest()[:10]
        return f"{t['method']}_{t['train_backend']}_{t['joint']}_{t['train_profile']}_s{t['seed']}_{digest}"

    @property
    def id(self) -> str:
        """Readable fields, then 10 hex digits of the hash of every field: the same cell, the same id."""
        digest = hashlib.sha256(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).hexdigest()[:10]
        method = self.method.replace(":", "-").replace("/", "-").replace(".", "-")
        robot = "" if self.robot == "none" else f"_{self.robot}"
        trained_under = "" if self.train_profile in ("", self.profile) else f"_{self.train_profile}-trained"
        return f"{method}_{self.train_backend}{robot}_{self.joint}_{self.profile}{trained_under}_s{self.seed}_{digest}"


FIELDS = {f.name: f for f in dataclasses.fields(Cell)}
DEFAULTS = Cell()


def _value(where: str, name: str, value: Any) -> Any:
    """`value` checked against the type of Cell's default for `name` (eval_backends: a list of names), the way
    training configs are read (flexbench.learn.train)."""
    from flexbench.learn.train import _typed
    from flexbench.runs import RunError

    if name == "eval_backends":
        if not (isinstance(value, list) and value and all(isinstance(v, str) for v in value)):
            raise SweepError(f"{where}: eval_backends: expected a non-empty list of backend names, got {value!r}")
        return tuple(value)
    try:
        return _typed(value, getattr(DEFAULTS, name), f"{where}: {name}")
    except RunError as exc:
        raise SweepError(str(exc)) from None


def _check(where: str, cell: Cell) -> Cell:
    """The cell with baselines' train_backend set to none; SweepError on a value no cell can run."""
    from flexbench.backends import BackendError, load_backend
    from flexbench.baselines import BASELINES
    from flexbench.profiles import ProfileError, load_profile

    if not (cell.trained or cell.method in BASELINES or ":" in cell.method):
        raise SweepError(f"{where}: method: expected {', '.join(TRAINED_METHODS + BASELINES)} or module:callable, "
                         f"got {cell.method!r}")
    if cell.robot != "none":
        from flexbench.robots import ROBOTS

        if cell.robot not in ROBOTS:
            raise SweepError(f"{where}: robot: expected none or one of {', '.join(ROBOTS)}, got {cell.robot!r}")
    if cell.joint not in ("prismatic", "revolute"):
        raise SweepError(f"{where}: joint: expected prismatic or revolute, got {cell.joint!r}")
    for name in ("profile", "train_profile") if cell.train_profile else ("profile",):
        try:
            load_profile(getattr(cell, name))  # every profile, robot cells included (flexbench.execution.profile)
        except ProfileError as exc:
            raise SweepError(f"{where}: {name}: {exc}") from None
    for name in ("trials", "eval_seeds", "episode_steps", "num_envs", "max_train_steps", "cpus"):
        if getattr(cell, name) < 1:
            raise SweepError(f"{where}: {name}: expected >= 1, got {getattr(cell, name)}")
    backends = (cell.train_backend,) * cell.trained + cell.eval_backends
    for backend in backends:
        try:
            load_backend(backend)
        except BackendError as exc:
            raise SweepError(f"{where}: {exc}") from None
    return cell if cell.trained else dataclasses.replace(cell, train_backend="none", train_profile="")


def load_sweep(path: Path) -> tuple[list[Cell], Path | None]:
    """The grid's cells (in grid order, duplicates dropped) and the `out:` folder of a sweep file. `cells:` is one
    grid (a mapping) or a list of grids, whose cells are taken in turn."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SweepError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    grids = data.get("cells") if isinstance(data, dict) else None
    grids = [grids] if isinstance(grids, dict) else grids
    if not (isinstance(grids, list) and grids and all(isinstance(g, dict) for g in grids)):
        raise SweepError(f"{path}: expected a mapping with 'cells:' (a mapping of cell fields, or a list of them)")
    unknown = sorted(set(data) - {"cells", "out"})
    if unknown:
        raise SweepError(f"{path}: unknown top-level key(s) {', '.join(map(str, unknown))}; expected cells, out")
    cells: dict[str, Cell] = {}
    for number, spec in enumerate(grids):
        where = f"{path}: cells" if len(grids) == 1 else f"{path}: cells[{number}]"
        for cell in _grid(where, spec):
            cells.setdefault(cell.id, cell)
    out = data.get("out")
    return list(cells.values()), (path.parent / out if isinstance(out, str) else None)


def _grid(where: str, spec: dict[Any, Any]) -> list[Cell]:
    """The checked cells of one grid: the product of its axes (a field given a list), in order."""
    bad = sorted(str(k) for k in spec if k not in FIELDS)
    if bad:
        raise SweepError(f"{where}: unknown cell field(s) {', '.join(bad)}; expected {', '.join(FIELDS)}")
    axes: dict[str, list[Any]] = {}
    for name, raw in spec.items():
        is_axis = isinstance(raw, list) and (name != "eval_backends" or all(isinstance(v, list) for v in raw))
        values = raw if is_axis else [raw]
        if not values:
            raise SweepError(f"{where}.{name}: an empty list gives no cells")
        axes[name] = [_value(where, name, v) for v in values]
    return [_check(where, Cell(**dict(zip(axes, combo)))) for combo in itertools.product(*axes.values())]


# ---- one cell -----------------------------------------------------------------------------------------------
def cell_dir(out: Path, cell: Cell) -> Path:
    return Path(out) / "cells" / cell.id


def is_done(out: Path, cell: Cell) -> bool:
    """True when the cell's cell.json says done (it is written after the cell's results)."""
    try:
        return json.loads((cell_dir(out, cell) / CELL_FILE).read_text())["status"] == DONE
    except (OSError, ValueError, KeyError, TypeError):
        return False


def training_dir(out: Path, cell: Cell) -> Path:
    """The training run folder a trained cell shares with every cell of the same training fields."""
    return Path(out) / "training" / cell.training_id


def train_once(cell: Cell, out: Path) -> Path:
    """The cell's training run folder, trained (or resumed from its checkpoint) unless finished; a lock file makes
    concurrent cells of the same training wait for one run rather than train twice."""
    import fcntl

    from flexbench.envs.force_space import EnvConfig
    from flexbench.learn.train import TrainConfig, Trainer
    from flexbench.runs import CARD_FILE, CHECKPOINT_FILE, is_finished

    folder = training_dir(out, cell)
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f"{cell.training_id}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not is_finished(folder):
            resume = (folder / CHECKPOINT_FILE).is_file()
            if not resume:  # a card without a checkpoint: nothing was learned yet, start afresh
                (folder / CARD_FILE).unlink(missing_ok=True)
            t = cell.training
            config = TrainConfig(backend=cell.train_backend, algo=cell.method, seed=cell.seed,
                                 objects=f"{cell.manifest}:{cell.train_split}", max_steps=cell.max_train_steps,
                                 max_time_s=cell.max_train_time_s, threads=cell.cpus,
                                 env=EnvConfig(joint=cell.joint, frame=cell.frame, profile=t["train_profile"],
                                               num_envs=cell.num_envs, episode_steps=cell.episode_steps))
            Trainer(config, folder, resume=resume).run()
    return folder


def run_cell(cell: Cell, out: Path, commit: str) -> dict[str, Any]:
    """Train (when the method is trained and its shared training run is not finished; resuming an interrupted
    run), evaluate on every eval backend, write the cell's results_raw.csv and then cell.json; returns cell.json's
    content. `commit` is the sweep's git commit (read once where the sweep starts: a cluster's workers may have no
    checkout)."""
    import torch

    import flexbench
    from flexbench.evaluation.eval import EvalConfig
    from flexbench.evaluation.results import RESULTS_FILE, write_results
    from flexbench.objects.splits import load_split, load_split_objects
    from flexbench.runs import atomic_write_bytes, hardware
    from flexbench.transfer import evaluate_everywhere

    start = time.perf_counter()
    torch.set_num_threads(cell.cpus)
    folder = cell_dir(out, cell)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ERROR_FILE).unlink(missing_ok=True)
    trained = train_once(cell, out) if cell.trained else None
    entries = [e for e in load_split(cell.manifest, cell.test_split) if e.joint_type == cell.joint]
    objects = [o for o in load_split_objects(cell.manifest, cell.test_split) if o.joint_type == cell.joint]
    # Baselines' evaluation seeds follow the cell's seed, so their seeds are independent samples too.
    first_seed = 0 if cell.trained else cell.seed * cell.eval_seeds
    config = EvalConfig(trials=cell.trials, seeds=cell.eval_seeds, first_seed=first_seed,
                        episode_steps=cell.episode_steps, profile=cell.profile)
    source, categories = str(trained) if trained else cell.method, [e.category for e in entries]
    provenance = (hardware(), flexbench.__version__, commit)
    if cell.robot == "none":
        rows = evaluate_everywhere(source, objects, categories, cell.eval_backends, config, cell.test_split,
                                   provenance, recorder_for=_recorder_for(cell, folder) if cell.record else None)
    else:
        rows = _robot_rows(cell, source, objects, categories, first_seed, provenance, folder)
    rows = [dataclasses.replace(r, run_id=cell.id) for r in rows]  # one cell, one run id (baselines included)
    write_results(folder / RESULTS_FILE, rows)
    record = {"id": cell.id, "status": DONE, "cell": dataclasses.asdict(cell), "rows": len(rows),
              "training": trained.name if trained else None, "wall_time_s": round(time.perf_counter() - start, 3)}
    atomic_write_bytes(json.dumps(record, indent=2).encode(), folder / CELL_FILE)
    return record


def _robot_rows(cell: Cell, source: str, objects: list, categories: list[str], first_seed: int,
               provenance: tuple[str, str, str], folder: Path) -> list:
    """results_raw rows of the cell's policy executed through its robot (grasp mode) on every eval backend; with
    `record`, every trial goes to FOLDER/recordings/<backend>.mcap (flexbench.execution.recording)."""
    from flexbench.baselines import resolve_policy
    from flexbench.evaluation.eval import result_rows
    from flexbench.execution.evaluate import evaluate_with_robot
    from flexbench.execution.executor import ExecConfig

    resolved = resolve_policy(source)
    rows = []
    for backend in cell.eval_backends:
        config = ExecConfig(robot=cell.robot, backend=backend, trials=cell.trials, seed=first_seed,
                            episode_steps=cell.episode_steps, profile=cell.profile)
        with _recorder_for(cell, folder)(backend) if cell.record else contextlib.nullcontext() as recorder:
            run = evaluate_with_robot(resolved.policy, objects, config, cell.eval_seeds, categories,
                                      recorder=recorder)
        rows += result_rows(run, resolved.card, resolved.method, backend, cell.test_split, *provenance)
    return rows


def _recorder_for(cell: Cell, folder: Path) -> Callable[[str], Any]:
    """backend -> the recorder of the cell's episodes there, FOLDER/recordings/<backend>.mcap: force-space episodes
    (McapRecorder) or robot trials (RobotRecorder)."""
    def recorder(backend: str) -> Any:
        (folder / "recordings").mkdir(exist_ok=True)
        path = folder / "recordings" / f"{backend}.mcap"
        meta = {"sweep_cell": cell.id, "backend": backend, "cell": dataclasses.asdict(cell)}
        if cell.robot != "none":
            from flexbench.execution.recording import RobotRecorder

            return RobotRecorder(path, cell.robot, meta)
        from flexbench.recording import McapRecorder

        return McapRecorder(path, run_meta=meta)
    return recorder


def _cell_process(cell: Cell, out: Path, commit: str) -> None:
    """A pool worker: run the cell; a Python error becomes the cell's error.txt (one line) and exit code 1."""
    try:
        run_cell(cell, out, commit)
    except BaseException as exc:
        message = " ".join(f"{type(exc).__name__}: {exc}".split())
        (cell_dir(out, cell) / ERROR_FILE).write_text(message + "\n")
        raise SystemExit(1) from None


# ---- running the grid ---------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    done: list[str]  # ids of cells done (now or before)
    skipped: list[str]  # ids of cells already done before this run
    failed: dict[str, str]  # id -> the last attempt's error
    results: Path | None  # the merged results_raw.csv (None when no cell is done)


Progress = Callable[[Cell, str], None]  # called with a cell and "done", "skipped", "retry" or "failed"


def run_sweep(cells: Sequence[Cell], out: Path, workers: int = 1, ray: bool = False,
              ray_address: str | None = None, progress: Progress = lambda cell, event: None,
              commit: str | None = None) -> SweepResult:
    """Run every cell not yet done (module docstring), then merge the done cells' rows into OUT/results_raw.csv.
    `commit` (default: read from this checkout now) is the git commit every cell's rows record."""
    out = Path(out)
    if ray_address is not None:
        check_ray_address(ray_address)
    out.mkdir(parents=True, exist_ok=True)
    skipped = [c for c in cells if is_done(out, c)]
    for c in skipped:
        progress(c, "skipped")
    todo = [c for c in cells if not is_done(out, c)]
    commit = git_commit() if commit is None else commit
    if ray or ray_address is not None:
        failed = _run_ray(todo, out, commit, workers, ray_address, progress)
    else:
        failed = _run_pool(todo, out, commit, workers, progress)
    done = [c for c in cells if is_done(out, c)]
    return SweepResult([c.id for c in done], [c.id for c in skipped], failed, merge_results(out, done))


def merge_results(out: Path, cells: Iterable[Cell]) -> Path | None:
    """OUT/results_raw.csv from the done cells' rows, in grid order (rows already there stay unless replaced)."""
    from flexbench.evaluation.results import RESULTS_FILE, read_results, write_results

    rows = [r for c in cells for r in read_results(cell_dir(out, c) / RESULTS_FILE)]
    return write_results(out / RESULTS_FILE, rows) if rows else None


def _run_pool(cells: Sequence[Cell], out: Path, commit: str, workers: int, progress: Progress) -> dict[str, str]:
    """Each attempt in its own process (forkserver: a clean, thread-free parent), `workers` at a time."""
    context = multiprocessing.get_context("forkserver")
    # imported once by the fork server, not by every cell: torch, the learners, evaluation, the curve plots
    context.set_forkserver_preload(["flexbench.learn.train", "flexbench.transfer", "matplotlib.pyplot"])
    saved = {k: os.environ.get(k) for k in CELL_ENV}
    os.environ.update(CELL_ENV)  # inherited by the fork server, which imports numpy and torch once
    try:
        return _pool_loop(context, cells, out, commit, workers, progress)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _pool_loop(context: Any, cells: Sequence[Cell], out: Path, commit: str, workers: int,
               progress: Progress) -> dict[str, str]:
    """Start attempts while their `cpus` fit in `workers` CPUs (one always runs, whatever its size), passing over a
    cell whose shared training run another running cell is still training; a failed first attempt goes back to the
    end of the queue."""
    queue = [(c, 1) for c in cells]
    running: dict[Any, tuple[Cell, int]] = {}
    failed: dict[str, str] = {}

    def startable(cell: Cell) -> bool:
        if running and sum(c.cpus for c, _ in running.values()) + cell.cpus > workers:
            return False
        return not (cell.trained and any(c.training_id == cell.training_id for c, _ in running.values())
                    and not is_finished(training_dir(out, cell)))

    while queue or running:
        while (ready := next((i for i, (c, _) in enumerate(queue) if startable(c)), None)) is not None:
            cell, attempt = queue.pop(ready)
            process = context.Process(target=_cell_process, args=(cell, out, commit), name=f"flexbench-cell-{cell.id}")
            process.start()
            running[process] = (cell, attempt)
        finished = multiprocessing.connection.wait([p.sentinel for p in running], timeout=1.0)
        for process in [p for p in running if p.sentinel in finished]:
            process.join()
            cell, attempt = running.pop(process)
            if process.exitcode == 0:
                progress(cell, "done")
                continue
            code = process.exitcode
            died = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            error = _read_error(out, cell) or f"the cell's process died ({died})"
            if attempt < ATTEMPTS:
                progress(cell, "retry")
                queue.append((cell, attempt + 1))
            else:
                failed[cell.id] = error
                progress(cell, "failed")
    return failed


def _read_error(out: Path, cell: Cell) -> str:
    try:
        return (cell_dir(out, cell) / ERROR_FILE).read_text().strip()
    except OSError:
        return ""


def check_ray_address(address: str) -> None:
    """SweepError unless something answers at a Ray address (host:port or ray://host:port; 'auto' is not checked)."""
    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise SweepError(f"--ray-address: expected host:port or ray://host:port, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as exc:
        raise SweepError(f"--ray-address {address}: nothing answers at {host}:{port} ({exc.strerror or exc})") from None


def _run_ray(cells: Sequence[Cell], out: Path, commit: str, workers: int, address: str | None,
             progress: Progress) -> dict[str, str]:
    """The same cells as Ray tasks (num_cpus = the cell's cpus, one retry) on a local Ray or a cluster."""
    import ray

    runtime_env = {"env_vars": dict(CELL_ENV)}
    if address is None:
        ray.init(num_cpus=max(1, workers), include_dashboard=False, runtime_env=runtime_env, log_to_driver=False)
    else:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    failed: dict[str, str] = {}
    try:
        task = ray.remote(max_retries=ATTEMPTS - 1, retry_exceptions=True)(run_cell)
        pending = {task.options(num_cpus=c.cpus, name=f"flexbench-cell-{c.id}").remote(c, str(out), commit): c
                   for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ready[0])
            try:
                ray.get(ready[0])
                progress(cell, "done")
            except Exception as exc:  # a task error or a dead worker, after its retry
                cause = getattr(exc, "cause", None) or exc
                failed[cell.id] = " ".join(f"{type(cause).__name__}: {cause}".split())
                progress(cell, "failed")
    finally:
        ray.shutdown()
    return failed
