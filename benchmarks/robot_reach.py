"""Reachability bound of the robot executor: per robot x bundled object, the fraction of placement yaws at which
a grasp proposal passes IK (an upper bound on success under the issue's placement protocol).

    .venv/bin/python benchmarks/robot_reach.py [--robots panda,ur5e,kinova3] [--yaws 24] [--backend mujoco]
        [--manifest default] [--split test] [--objects ID,ID]

Per object one scene holds every yaw of a uniform grid over the joint type's range (the executor's placement,
flexbench.execution.executor), as instances. For each yaw: does the handle point lie within the arm's reach at
all (position-only IK), does any grasp proposal pass IK (pre-grasp and grasp, the executor's `first_reachable`),
and does one of the first MAX_GRASP_RANKS (what the executor tries). No dynamics stepping. Printed per robot x
category and per object, with the yaws reached. Exit code 0 when it ran, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import defaultdict

import numpy as np
from rich.console import Console
from rich.table import Table

from flexbench.execution import ExecConfig
from flexbench.execution.executor import MAX_GRASP_RANKS, PRE_GRASP, YAW_RANGE, build_robot_scene
from flexbench.execution.grasp import GRIPPER_STROKE, GraspError, IKConfig, first_reachable, propose_grasps, solve_ik
from flexbench.geometry import transform_points
from flexbench.objects.mesh import ObjectError
from flexbench.objects.model import ArticulatedObject
from flexbench.objects.splits import SplitError, select_split_objects
from flexbench.robots import ROBOTS, robot as robot_description


def yaw_grid(joint: str, count: int) -> np.ndarray:
    """`count` yaws evenly spread over the joint type's range, both ends included."""
    lo, hi = YAW_RANGE[joint]
    return np.linspace(lo, hi, count)


def reach(obj: ArticulatedObject, robot: str, backend: str, yaws: np.ndarray) -> dict[str, np.ndarray]:
    """Per yaw: handle point within reach, any proposal passes IK, one of the executor's first ranks does."""
    scene = build_robot_scene(obj, ExecConfig(robot=robot, backend=backend, trials=len(yaws)), yaws)
    try:
        view, desc = scene.robots, scene.robots.description
        n = len(yaws)
        links = scene.link_poses().copy()
        home = np.tile(desc.home, (n, 1))
        point = np.zeros((n, 7))
        point[:, :3] = transform_points(links, np.tile(obj.handle_points.mean(axis=0), (n, 1)))
        point[:, 3] = 1.0
        _, point_ok = solve_ik(view, np.arange(n), point, home, IKConfig(orient=False))
        try:
            candidates = propose_grasps(obj, GRIPPER_STROKE[desc.gripper.name])
        except GraspError:
            candidates = []
        chosen, _, _ = first_reachable(view, links, candidates, home, PRE_GRASP)
        return {"point": point_ok, "any": chosen >= 0, "ranked": (chosen >= 0) & (chosen < MAX_GRASP_RANKS),
                "proposals": np.full(n, len(candidates))}
    finally:
        scene.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default=",".join(ROBOTS))
    parser.add_argument("--yaws", type=int, default=24)
    parser.add_argument("--backend", default="mujoco")
    parser.add_argument("--manifest", default="default", help="split manifest: a bundled name or a YAML file")
    parser.add_argument("--split", default="test")
    parser.add_argument("--objects", default="", help="comma-separated object ids of the split (default: all)")
    args = parser.parse_args(argv)
    console = Console(width=150)  # object ids whole when piped
    try:
        robots = [robot_description(r).name for r in args.robots.split(",") if r]
        if args.yaws < 2:
            raise ValueError(f"--yaws: expected >= 2, got {args.yaws}")
        chosen = select_split_objects(args.manifest, args.split, [o for o in args.objects.split(",") if o])
    except (SplitError, ObjectError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    per_object = Table(title=f"reach per object ({args.yaws} yaws over the joint type's range, {args.backend})")
    for col in ("robot", "object", "proposals", "point", "any grasp", f"first {MAX_GRASP_RANKS}", "grasp yaws (deg)"):
        per_object.add_column(col, justify="left" if col in ("robot", "object", "grasp yaws (deg)") else "right")
    summary = Table(title="reachable fraction of yaws per robot x category (upper bound on success)")
    for col in ("robot", "category", "yaws", "point in reach", "any grasp passes IK", f"first {MAX_GRASP_RANKS} ranks"):
        summary.add_column(col, justify="left" if col in ("robot", "category") else "right")
    start = time.perf_counter()
    for name in robots:
        totals: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
        for entry, obj in chosen:
            yaws = yaw_grid(obj.joint_type, args.yaws)
            r = reach(obj, name, args.backend, yaws)
            for key in ("point", "any", "ranked"):
                totals[entry.category][key].append(r[key])
            reached = np.degrees(yaws[r["any"]])
            span = f"{reached.min():.0f}..{reached.max():.0f}" if len(reached) else "-"
            per_object.add_row(name, entry.id, str(r["proposals"][0]), f"{r['point'].mean():.2f}",
                               f"{r['any'].mean():.2f}", f"{r['ranked'].mean():.2f}", span)
        for category, t in totals.items():
            point, any_, ranked = (np.concatenate(t[k]) for k in ("point", "any", "ranked"))
            summary.add_row(name, category, str(len(point)), f"{point.mean():.2f}", f"{any_.mean():.2f}",
                            f"{ranked.mean():.2f}")
    console.print(per_object)
    console.print(summary)
    console.print(f"{len(robots)} robot(s) x {len(chosen)} object(s) x {args.yaws} yaws in "
                  f"{time.perf_counter() - start:.1f} s wall; yaw range revolute "
                  f"[{math.degrees(YAW_RANGE['revolute'][0]):.0f}, {math.degrees(YAW_RANGE['revolute'][1]):.0f}] deg, "
                  f"prismatic [{math.degrees(YAW_RANGE['prismatic'][0]):.0f}, "
                  f"{math.degrees(YAW_RANGE['prismatic'][1]):.0f}] deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
