"""Wall time and success of one robot x backend x split through the robot executor (flexbench.execution).

    .venv/bin/python benchmarks/robot_eval.py [--robot panda] [--backends mujoco,pybullet,sapien]
        [--policy analytic|RUN] [--manifest default] [--split test] [--objects ID,ID] [--trials 3] [--seeds 1] [--start-open 0]
        [--grasp grasp|attach]

Per backend: success and every failure reason per category (counted, every failed trial once), the trials run and
the wall time of the whole split. Wall times need a quiet machine to compare. Exit code 0 when it ran, 2 on bad
input.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from flexbench.baselines import resolve_policy
from flexbench.execution import ExecConfig
from flexbench.execution.evaluate import evaluate_with_robot
from flexbench.learn.policy import PolicyError
from flexbench.objects.mesh import ObjectError
from flexbench.objects.splits import SplitError, load_split, load_split_objects


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--backends", default="mujoco,pybullet,sapien")
    parser.add_argument("--policy", default="analytic")
    parser.add_argument("--manifest", default="default", help="split manifest: a bundled name or a YAML file")
    parser.add_argument("--split", default="test")
    parser.add_argument("--objects", default="", help="comma-separated object ids of the split (default: all)")
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--start-open", type=float, default=0.0)
    parser.add_argument("--grasp", default="grasp", help="grasp (friction grasp) or attach (TCP welded to the handle)")
    args = parser.parse_args(argv)
    console = Console()
    try:
        policy = resolve_policy(args.policy).policy
        entries = load_split(args.manifest, args.split)
        objects = load_split_objects(args.manifest, args.split)
        wanted = [o for o in args.objects.split(",") if o]
        unknown = sorted(set(wanted) - {e.id for e in entries})
        if unknown:
            raise SplitError(f"--objects: {', '.join(unknown)} not in split {args.split!r}")
        chosen = [(e, o) for e, o in zip(entries, objects) if not wanted or e.id in wanted]
        configs = [ExecConfig(robot=args.robot, backend=b, grasp=args.grasp, trials=args.trials,
                              start_open=args.start_open) for b in args.backends.split(",")]
        for c in configs:
            c.check()
    except (PolicyError, SplitError, ObjectError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = Table(title=f"{args.policy} through {args.robot} ({args.grasp}), split {args.split}, {args.seeds} seed(s) x "
                        f"{args.trials} trials")
    for col in ("backend", "category", "success", "trials", "failures", "wall s"):
        table.add_column(col, justify="left" if col in ("backend", "category", "failures") else "right")
    for config in configs:
        total = args.trials * args.seeds * len(chosen)
        start = time.perf_counter()
        with Progress(console=console, transient=True) as progress:
            task = progress.add_task(f"{config.backend}", total=total)
            run = evaluate_with_robot(policy, [o for _, o in chosen], config, args.seeds, [e.category for e, _ in chosen],
                                      progress=lambda n, t=task: progress.advance(t, n))
        wall = time.perf_counter() - start
        for category in dict.fromkeys(run.categories):
            results = [r for r in run.results if run.categories[r.object_index] == category]
            if not results:
                continue
            success = np.concatenate([r.successes for r in results])
            reasons = Counter(f for r in results for f in r.failures if f)
            table.add_row(config.backend, category, f"{success.mean():.2f}", str(len(success)),
                          ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "-", f"{wall:.1f}")
        console.print(f"{config.backend}: {total} trials of {args.robot} in {wall:.1f} s wall")
    console.print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
