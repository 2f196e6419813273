"""Joint estimation accuracy: a synthetic grid, and every backend on the bundled test objects.

    .venv/bin/python benchmarks/estimation.py [--trials 10] [--backends mujoco,sapien,pybullet] [--seed 0]

1. Type accuracy on synthetic trajectories (160 evenly spaced points, the paper's 4 x 40 probe steps, Gaussian
   noise per axis, 3 outliers displaced 1-5 cm): arcs per angle (5..90 deg) x radius (0.1..1 m) x noise (0..2 mm),
   each cell with its curvature SNR (sum of squared arc-to-line distances / noise^2; below ~50 no estimator tells
   an arc from a line reliably), and lines of the same lengths.
   Then how many type calls `JointEstimate.identifiable` vouches for, how many of those are right, and how many of
   the wrong calls it flags.
2. Axis error at 1 mm noise per arc cell: median and 99th percentile against the Cramer-Rao bound on its
   standard deviation, and the median standard deviation the estimator reports.
3. Per backend x bundled test object (datasets/default, split test; one scene per backend, random yaws, 40 %
   open, the default probe): type right?, axis error (deg), hinge offset from the true axis (mm).
Times are process CPU seconds. Exit code 0 when every bundled object gets its type on every backend, 1 otherwise,
2 bad input.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from flexbench.backends import BackendError, make_backend
from flexbench.estimation import EstimationError, estimate_joint
from flexbench.estimation.fit import IDENTIFIABLE_SNR
from flexbench.estimation.probe import probe, set_open_fraction, world_directions
from flexbench.estimation.synthetic import arc_trajectory, axis_bound_deg, curvature_snr, line_trajectory
from flexbench.estimation.truth import angle_deg, estimate_error
from flexbench.objects.splits import SplitError, load_split_objects

ANGLES_DEG = (5, 10, 20, 45, 90)
RADII = (0.1, 0.3, 1.0)
NOISES = (0.0, 0.5e-3, 1e-3, 2e-3)
OPEN = 0.4
SPACING_M = 3.0


def synthetic_grid(trials: int, seed: int, progress: Progress) -> tuple[dict, float]:
    """Per (angle, radius, noise): arc and line type accuracy, SNR, arc axis errors, bounds, reported stds, and
    (right, identifiable) per type call."""
    cells, fits, cpu = {}, 0, 0.0
    task = progress.add_task("synthetic grid", total=len(ANGLES_DEG) * len(RADII) * len(NOISES))
    for angle in ANGLES_DEG:
        for radius in RADII:
            for noise in NOISES:
                rng = np.random.default_rng([seed, angle, int(radius * 10), int(noise * 1e5)])
                cell = {"arc_ok": 0, "line_ok": 0, "errors": [], "bounds": [], "stds": [], "calls": []}
                for _ in range(trials):
                    arc = arc_trajectory(rng, angle, radius, noise)
                    line = line_trajectory(rng, np.radians(angle) * radius, noise)
                    for traj, key in ((arc, "arc_ok"), (line, "line_ok")):
                        start = time.process_time()
                        try:
                            est = estimate_joint(traj.points)
                        except EstimationError:
                            est = None
                        cpu += time.process_time() - start
                        fits += 1
                        if est is not None:
                            cell["calls"].append((est.joint_type == traj.joint_type, est.identifiable))
                        if est is not None and est.joint_type == traj.joint_type:
                            cell[key] += 1
                            if traj is arc and noise > 0:
                                cell["errors"].append(angle_deg(est.axis, arc.axis))
                                cell["bounds"].append(axis_bound_deg(arc, noise))
                                cell["stds"].append(est.axis_std_deg)
                cell["snr"] = curvature_snr(arc.clean, noise)
                cells[(angle, radius, noise)] = cell
                progress.advance(task)
    return cells, cpu / fits


def backend_rows(names: list[str], seed: int, progress: Progress) -> tuple[dict, list]:
    """Per backend: per test object (type right, axis error deg, hinge offset mm), and the probe's CPU time."""
    objects = load_split_objects("default", "test")
    rng = np.random.default_rng(seed)
    n = len(objects)
    poses = np.c_[SPACING_M * np.arange(n), np.zeros((n, 2)), rng.uniform(-np.pi, np.pi, n)]
    handles = np.array([o.handle_points[rng.integers(len(o.handle_points))] for o in objects])
    results = {}
    task = progress.add_task("backends", total=len(names))
    for name in names:
        with make_backend(name) as backend:
            backend.build(objects, poses)
            set_open_fraction(backend, OPEN)
            opening = world_directions(backend, ("forward",))[0]
            start = time.process_time()
            trajectories = probe(backend, handles)
            probe_cpu = time.process_time() - start
        rows = []
        for obj, pose, traj, forward in zip(objects, poses, trajectories, opening):
            try:
                err = estimate_error(estimate_joint(traj, positive_direction=forward), obj, pose, traj[0])
                rows.append((err.type_correct, err.axis_error_deg, err.origin_error_m * 1e3))
            except EstimationError:
                rows.append((False, float("nan"), float("nan")))
        results[name] = (rows, probe_cpu)
        progress.advance(task)
    return results, objects


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=10, help="trajectories per cell and kind (arc, line)")
    parser.add_argument("--backends", default="mujoco,sapien,pybullet", help="comma-separated backends ('' for none)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.trials < 1:
        print("error: --trials: expected >= 1", file=sys.stderr)
        return 2
    names = [b for b in args.backends.split(",") if b]
    console = Console(width=120)
    try:
        with Progress(console=console, transient=True) as progress:
            cells, cpu_per_fit = synthetic_grid(args.trials, args.seed, progress)
            backends, objects = backend_rows(names, args.seed, progress) if names else ({}, [])
    except (BackendError, SplitError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    noise_cols = [f"{n * 1e3:g} mm" for n in NOISES]
    table = Table(title=f"1. type accuracy, arcs | lines of the arc's length ({args.trials} each; curvature SNR)")
    table.add_column("arc")
    for col in noise_cols:
        table.add_column(col, justify="right")
    for angle in ANGLES_DEG:
        for radius in RADII:
            row = []
            for noise in NOISES:
                c = cells[(angle, radius, noise)]
                snr = "inf" if noise == 0 else f"{c['snr']:.3g}"
                row.append(f"{c['arc_ok'] / args.trials:.0%} | {c['line_ok'] / args.trials:.0%} ({snr})")
            table.add_row(f"{angle} deg x {radius} m", *row)
    console.print(table)
    arcs_ok = sum(c["arc_ok"] for c in cells.values())
    identifiable = [c for c in cells.values() if c["snr"] >= IDENTIFIABLE_SNR]
    console.print(
        f"all cells: arcs {arcs_ok / (len(cells) * args.trials):.1%}, lines "
        f"{sum(c['line_ok'] for c in cells.values()) / (len(cells) * args.trials):.1%}; "
        f"cells with SNR >= {IDENTIFIABLE_SNR:g} "
        f"({len(identifiable)} of {len(cells)}): arcs {sum(c['arc_ok'] for c in identifiable) / (len(identifiable) * args.trials):.1%}, "
        f"lines {sum(c['line_ok'] for c in identifiable) / (len(identifiable) * args.trials):.1%}; "
        f"{cpu_per_fit * 1e3:.1f} ms CPU per estimate"
    )
    calls = [call for c in cells.values() for call in c["calls"]]
    flagged = [right for right, identifiable in calls if identifiable]
    wrong = [identifiable for right, identifiable in calls if not right]
    console.print(
        f"identifiable calls (JointEstimate.identifiable): {len(flagged)} of {len(calls)}, {np.mean(flagged):.1%} of "
        f"them right; wrong calls: {len(wrong)}, {1 - np.mean(wrong) if wrong else 1:.1%} of them flagged "
        f"not identifiable"
    )

    table = Table(title="2. axis error at 1 mm noise (arcs typed right), deg")
    for col in ("arc", "median", "p99", "bound (std)", "reported std (median)"):
        table.add_column(col, justify="right")
    for angle in ANGLES_DEG:
        for radius in RADII:
            c = cells[(angle, radius, 1e-3)]
            if c["errors"]:
                table.add_row(f"{angle} deg x {radius} m", f"{np.median(c['errors']):.2f}", f"{np.percentile(c['errors'], 99):.2f}",
                              f"{np.median(c['bounds']):.2f}", f"{np.median(c['stds']):.2f}")
            else:
                table.add_row(f"{angle} deg x {radius} m", "-", "-", "-", "-")
    console.print(table)

    failed = False
    if backends:
        table = Table(title="3. bundled test objects: type right, axis error (deg), hinge offset (mm)")
        table.add_column("object")
        for name in backends:
            table.add_column(name, justify="right")
        for i, obj in enumerate(objects):
            row = []
            for name, (rows, _) in backends.items():
                ok, axis_err, hinge = rows[i]
                failed |= not ok
                cell = f"{'yes' if ok else '[red]NO[/]'} {axis_err:.3f}"
                row.append(cell + (f" {hinge:.2f}" if obj.joint_type == "revolute" else ""))
            table.add_row(f"{obj.name} ({obj.joint_type})", *row)
        console.print(table)
        for name, (rows, probe_cpu) in backends.items():
            console.print(f"{name}: {sum(r[0] for r in rows)}/{len(rows)} types right, max axis error "
                          f"{np.nanmax([r[1] for r in rows]):.3f} deg, probe {probe_cpu:.2f} s CPU for {len(rows)} instances")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
