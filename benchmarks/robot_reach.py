"""Reachability bound of the robot executor: per robot x bundled object, the fraction of placement yaws at which
a grasp proposal passes IK (an upper bound on success under the issue's placement protocol).

    .venv/bin/python benchmarks/robot_reach.py [--robots panda,ur5e,kinova3] [--yaws 24] [--backend mujoco]
        [--manifest default] [--split test] [--objects ID,ID]

Per object one scene holds every yaw of a uniform grid over the joint type's range (the executor's placement,
flexbench.execution.executor), as instances. For each yaw: does the handle point lie within the arm's reach at
all (position-only IK), does a proposal approaching straight along -normal pass IK (pre-grasp and grasp, the
executor's `first_reachable`), does any proposal (tilted approaches included: what the executor tries), and does
one, held rigidly on the moving link, stay within IK (joint limits included) as the part opens to 0.8 (what
success asks: the executor's `path_reachable`, solved from 0.8 back to closed on one elbow branch; indicative, not a
strict bound: the OSC tracks looser than IK's 5 mm / 3 deg). No dynamics stepping and no collision checks. Printed per robot x category and per object, with the yaws reached. Exit code 0 when it ran, 2 on bad input.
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
from flexbench.execution.executor import PRE_GRASP, YAW_RANGE, build_robot_scene
from flexbench.execution.grasp import (GRIPPER_STROKE, GRIPPER_TIP, GraspError, IKConfig, first_reachable,
                                      propose_grasps, solve_ik)
from flexbench.execution.path import path_reachable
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
    """Per yaw: handle point within reach, a proposal approaching along -normal passes IK, any proposal does, and
    one stays within IK to 0.8 open clear of the joint limits (path_reachable)."""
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
            name = desc.gripper.name
            candidates = propose_grasps(obj, GRIPPER_STROKE[name], GRIPPER_TIP[name])
        except GraspError:
            candidates = []
        straight = [c for c in candidates if c.tilt == 0.0]
        straight_ok = first_reachable(view, links, straight, home, PRE_GRASP)[0] >= 0
        chosen = first_reachable(view, links, candidates, home, PRE_GRASP)[0]
        # the executor's path choice: a grasp held on the moving link to 0.8 open by IK on one elbow branch
        path_ok = path_reachable(scene, candidates, home, PRE_GRASP, 0.0, 0.8, chosen >= 0).chosen >= 0
        return {"point": point_ok, "straight": straight_ok, "any": chosen >= 0, "path": path_ok,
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
    for col in ("robot", "object", "proposals", "point", "straight", "any grasp", "path to 0.8", "grasp yaws (deg)"):
        per_object.add_column(col, justify="left" if col in ("robot", "object", "grasp yaws (deg)") else "right")
    summary = Table(title="reachable fraction of yaws per robot x category (upper bound on success)")
    for col in ("robot", "category", "yaws", "point in reach", "straight approach passes IK", "any grasp passes IK",
                "grasp held to 0.8 open"):
        summary.add_column(col, justify="left" if col in ("robot", "category") else "right")
    start = time.perf_counter()
    for name in robots:
        totals: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
        for entry, obj in chosen:
            yaws = yaw_grid(obj.joint_type, args.yaws)
            r = reach(obj, name, args.backend, yaws)
            for key in ("point", "straight", "any", "path"):
                totals[entry.category][key].append(r[key])
            reached = np.degrees(yaws[r["any"]])
            span = f"{reached.min():.0f}..{reached.max():.0f}" if len(reached) else "-"
            per_object.add_row(name, entry.id, str(r["proposals"][0]), f"{r['point'].mean():.2f}",
                               f"{r['straight'].mean():.2f}", f"{r['any'].mean():.2f}", f"{r['path'].mean():.2f}", span)
        for category, t in totals.items():
            point, straight, any_, path = (np.concatenate(t[k]) for k in ("point", "straight", "any", "path"))
            summary.add_row(name, category, str(len(point)), f"{point.mean():.2f}", f"{straight.mean():.2f}",
                            f"{any_.mean():.2f}", f"{path.mean():.2f}")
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
