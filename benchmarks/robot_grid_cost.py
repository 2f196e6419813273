"""Wall time of the tiny robot grid (leaderboards/robots_tiny.yaml: one robot, backend and object, 2 trials, a
trained policy and the analytic baseline) through `flexbench sweep`, and the full robot grid's cost extrapolated
from it (leaderboards/robots_sweep.yaml).

    .venv/bin/python benchmarks/robot_grid_cost.py [--workers 2] [--per-backend] [--seeds 1] [--trials 2] [--out DIR]

Run from the repository root (the tiny grid's manifest path is relative to it). The extrapolation: every trial of
the full grid costs what one trial of the tiny analytic cell did (its cell wall time over its trials, startup and
scene building included, on MuJoCo), every training run costs the tiny trained cell's training time (a prismatic
run: revolute runs take longer), spread over `workers` pool workers. With --per-backend the analytic cell is also
run with 2 and 6 trials on every backend of the full grid, and the extrapolation uses each backend's own cost: a
fixed part per cell and backend (startup, scenes) and a part per trial (the difference of the two runs over 4).
The cost of a smaller grid (the first --seeds seeds, --trials trials) is printed too. Random and constant trials run to the step cap, so they cost more than the analytic trials measured here. Wall
times need a quiet machine. Exit code 0 when it ran, 1 when a tiny cell failed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

from flexbench.objects.splits import SplitError, load_split
from flexbench.sweep import CELL_FILE, SweepError, cell_dir, load_sweep, run_sweep, training_dir

LEADERBOARDS = Path(__file__).resolve().parents[1] / "leaderboards"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="pool workers the full grid is spread over")
    parser.add_argument("--per-backend", action="store_true", help="also time the analytic cell on every backend")
    parser.add_argument("--seeds", type=int, default=1, help="seeds of the smaller grid also costed")
    parser.add_argument("--trials", type=int, default=2, help="trials per object of the smaller grid also costed")
    parser.add_argument("--out", type=Path, default=None, help="where the tiny sweep is written (default: temporary)")
    args = parser.parse_args(argv)
    try:
        tiny, _ = load_sweep(LEADERBOARDS / "robots_tiny.yaml")
        full, _ = load_sweep(LEADERBOARDS / "robots_sweep.yaml")
        objects = {c.joint: len([e for e in load_split(c.manifest, c.test_split) if e.joint_type == c.joint])
                   for c in full}
    except (SweepError, SplitError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="flexbench_robot_grid_") as scratch:
        out = args.out or Path(scratch)
        start = time.perf_counter()
        result = run_sweep(tiny, out, workers=1)
        wall = time.perf_counter() - start
        if result.failed:
            print(f"error: tiny cell(s) failed: {result.failed}", file=sys.stderr)
            return 1
        cells = {c: json.loads((cell_dir(out, c) / CELL_FILE).read_text()) for c in tiny}
        train_s = max(json.loads((training_dir(out, c) / "run_card.json").read_text())["wall_time_s"]
                      for c in tiny if c.trained)
        baseline = next(c for c in tiny if not c.trained)
        per_trial = cells[baseline]["wall_time_s"] / (baseline.trials * len(baseline.eval_backends))
        print(f"tiny grid: {len(tiny)} cells in {wall:.1f} s wall (sweep start to merged results)")
        for c, record in cells.items():
            print(f"  {c.id}: {record['wall_time_s']:.1f} s")
        print(f"  per trial (analytic cell / its trials): {per_trial:.2f} s; training (trained cell): {train_s:.1f} s")
        backends = sorted({b for c in full for b in c.eval_backends})
        cost = {b: (0.0, per_trial) for b in backends}  # backend -> (fixed s per cell, s per trial)
        if args.per_backend:
            cost = {b: backend_cost(dataclasses.replace(baseline, eval_backends=(b,)), out) for b in backends}
            for b, (fixed, trial) in cost.items():
                print(f"  {b}: {fixed:.1f} s per cell (startup, scenes) + {trial:.2f} s per trial")
    smaller = [dataclasses.replace(c, trials=args.trials) for c in full if c.seed < args.seeds]
    for name, grid in (("full grid", full), (f"{args.seeds} seed(s), {args.trials} trials", smaller)):
        trials = sum(c.trials * c.eval_seeds * len(c.eval_backends) * objects[c.joint] for c in grid)
        trained = len({c.training_id for c in grid if c.trained})  # training runs: shared by their cells
        total = trained * train_s + sum(cost[b][0] + cost[b][1] * c.trials * c.eval_seeds * objects[c.joint]
                                        for c in grid for b in c.eval_backends)
        print(f"{name}: {len(grid)} cells ({trained} training runs), {trials} robot trials; "
              f"{total:.0f} s of cell time = {total / 3600:.1f} h on 1 worker, "
              f"{total / 3600 / args.workers:.1f} h on {args.workers} workers")
    return 0


def backend_cost(cell, out: Path) -> tuple[float, float]:
    """(fixed seconds per cell, seconds per trial) of `cell` on its one backend, from runs with 2 and 6 trials."""
    walls = []
    for trials in (2, 6):
        sized = dataclasses.replace(cell, trials=trials)
        if run_sweep([sized], out, workers=1).failed:
            raise SystemExit(f"error: the analytic cell failed on {cell.eval_backends[0]}")
        walls.append(json.loads((cell_dir(out, sized) / CELL_FILE).read_text())["wall_time_s"])
    per_trial = max(0.0, (walls[1] - walls[0]) / 4)
    return max(0.0, walls[0] - 2 * per_trial), per_trial


if __name__ == "__main__":
    sys.exit(main())
