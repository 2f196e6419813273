"""`flexbench eval`: force-space success of a policy on held-out objects, written as results_raw.csv rows."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Callable

import typer

from flexbench.cli import require_backend

if TYPE_CHECKING:
    from flexbench.evaluation.eval import EvalRun
    from flexbench.learn.policy import Policy


def parse_angle(text: str) -> float:
    """An angle in rad: a number, 'pi', or 'pi/K' / 'K*pi' forms such as pi/2 or 0.5pi."""
    t = text.strip().lower().replace(" ", "")
    try:
        if "pi" not in t:
            return float(t)
        head, _, tail = t.partition("pi")
        factor = float(head.rstrip("*")) if head.rstrip("*") else 1.0
        divisor = float(tail.lstrip("/")) if tail else 1.0
        return factor * math.pi / divisor
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not an angle (examples: 3.14, pi, pi/2, 0.5pi)") from None


PROFILE_HELP = "Physics profile: matched (identical physics), randomized (per-episode draws from datasets/profiles/randomized_vN.yaml), native (each simulator's own URDF defaults); NAME_vN picks a version."
POLICY_HELP = "random, constant, analytic (built-in baselines, exact names: a run folder called random is ./random), module:callable (a function or object mapping states (N, 6) to forces (N, 3)), or a training run folder."


def profile_id(name: str) -> str:
    """The versioned id of a --profile value (exit 2 with one line for an unknown one)."""
    from flexbench.profiles import ProfileError, load_profile

    try:
        return load_profile(name).id
    except ProfileError as exc:
        typer.echo(f"error: --profile: {exc}", err=True)
        raise typer.Exit(2) from None


def evaluate(
    policy: Annotated[str, typer.Option("--policy", help=POLICY_HELP)],
    backend: Annotated[str, typer.Option("--backend", help="Simulator to evaluate in (a registered backend: mujoco, sapien, pybullet, or a plugin).")] = "mujoco",
    profile: Annotated[str, typer.Option("--profile", help=PROFILE_HELP)] = "matched",
    split: Annotated[str, typer.Option("--split", help="Split of --manifest to evaluate on.")] = "test",
    manifest: Annotated[str, typer.Option("--manifest", help="Split manifest: a bundled name or a YAML file.")] = "default",
    trials: Annotated[int, typer.Option("--trials", min=1, help="Episodes per object per seed.")] = 20,
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Independent seeds (mean and std over them).")] = 10,
    yaw_range: Annotated[str, typer.Option("--yaw-range", help="Object yaw uniform in (-YAW, YAW), rad (pi, pi/2, 0.3 ...).")] = "pi",
    out: Annotated[Path, typer.Option("--out", help="Folder for results_raw.csv (rows merged into an existing file).")] = Path("results"),
    robot: Annotated[str, typer.Option("--robot", help="Execute through an arm (panda, ur5e, kinova3): grasp, probe, estimate, then the policy's forces as OSC targets; none = force space.")] = "none",
    grasp: Annotated[str, typer.Option("--grasp", help="With --robot: how the hand holds the handle: grasp (friction grasp with the robot's gripper) or attach (the TCP welded to the handle at the grasp pose: control without grasping).")] = "grasp",
    start_open: Annotated[float, typer.Option("--start-open", help="With --robot: the opening fraction objects start at (0 closed; the authors' code uses 0.4).")] = 0.0,
    record: Annotated[Path | None, typer.Option("--record", help="With --robot: record every trial to this MCAP file (joint states, TCP, OSC targets, forces, /tf of every arm link, the robot's URDF).")] = None,
) -> None:
    """Success, steps to open and chi per object and per category (mean and std over seeds), no robot.

    Exit codes: 0 done, 2 bad input (unknown policy, profile, split, backend, or a policy file that does not match its run card)."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    import flexbench
    from flexbench.backends import BackendError
    from flexbench.baselines import resolve_policy
    from flexbench.evaluation.eval import EvalConfig, evaluate_policy, result_rows
    from flexbench.evaluation.results import RESULTS_FILE, write_results
    from flexbench.learn.policy import PolicyError
    from flexbench.runs import RunError, git_commit, hardware
    from flexbench.objects.mesh import ObjectError
    from flexbench.objects.loader import load_object
    from flexbench.objects.splits import SplitError, load_split

    import torch

    torch.set_num_threads(1)  # tiny batches: more threads only contend with the simulator
    console = Console(stderr=True)
    require_backend(backend)
    if record is not None and robot == "none":
        typer.echo("error: --record needs --robot (force-space episodes are recorded by `flexbench record`)", err=True)
        raise typer.Exit(2)
    angle = parse_angle(yaw_range)
    profile = profile_id(profile)
    try:
        resolved = resolve_policy(policy)
        entries = load_split(manifest, split)
        objects = [load_object(e.path, target_link=e.link, joint_type=e.joint_type, scale=e.scale, category=e.category) for e in entries]
    except (PolicyError, RunError, SplitError, ObjectError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    pol = resolved.policy
    config = EvalConfig(backend=backend, trials=trials, seeds=seeds, yaw_range=angle, profile=profile)
    total = sum(trials * seeds for o in objects if pol.joint in (None, o.joint_type))
    if total == 0:
        typer.echo(f"error: split {split!r} has no {pol.joint} objects for this policy", err=True)
        raise typer.Exit(2)
    try:
        with Progress(console=console, transient=True) as progress:
            task = progress.add_task(f"eval on {backend} ({profile})" + ("" if robot == "none" else f", {robot}"), total=total)
            advance = lambda n: progress.advance(task, n)  # noqa: E731
            categories = [e.category for e in entries]
            if robot == "none":
                run = evaluate_policy(pol, objects, config, progress=advance, categories=categories)
            else:
                run = robot_run(pol, objects, categories, robot, backend, grasp, start_open, trials, seeds, profile, advance,
                                record)
    except (BackendError, PolicyError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    method = resolved.method
    rows = result_rows(run, resolved.card, method, backend, split, hardware(), flexbench.__version__, git_commit())
    path = write_results(out / RESULTS_FILE, rows)

    placed = f"yaw +-{angle:.2f}" if robot == "none" else f"{robot}, {run.grasp_mode}, the executor's yaw ranges"
    for by in ("object", "category"):
        table = Table(title=f"{method} on {backend}, {profile}: per {by}",
                      caption=f"split {split}, {seeds} seeds x {trials} trials, {placed}; steps to open censored at {config.episode_steps}")
        for col in (by, "joint", "success", "std", "episodes", "steps", "chi"):
            table.add_column(col, justify="left" if col in (by, "joint") else "right")
        for name, joint, mean, std, n, steps, chi in run.table(by):
            table.add_row(name, joint, f"{mean:.3f}", "-" if math.isnan(std) else f"{std:.3f}", str(n), f"{steps:.1f}",
                          f"{chi:.3f}")
        Console().print(table)
    if robot != "none":
        from flexbench.execution.evaluate import failure_table

        Console().print(failure_table(run))
    console.print(f"wrote {len(rows)} rows to {path}")


def robot_run(pol: Policy, objects: list, categories: list[str], robot: str, backend: str, grasp: str,
              start_open: float, trials: int, seeds: int, profile: str, advance: Callable[[int], None],
              record: Path | None = None) -> EvalRun:
    """The robot evaluation behind `--robot`, recorded to `record` if given (exit 2 with one line for a bad robot,
    grasp mode, fraction or profile, or a robot whose URDF is not exported)."""
    from flexbench.execution import ExecConfig
    from flexbench.execution.evaluate import evaluate_with_robot
    from flexbench.execution.recording import RobotRecorder, RobotRecordingError

    config = ExecConfig(robot=robot, backend=backend, grasp=grasp, trials=trials, start_open=start_open, profile=profile)
    try:
        config.check()
    except ValueError as exc:
        typer.echo(f"error: --robot/--grasp/--start-open/--profile: {exc}", err=True)
        raise typer.Exit(2) from None
    if record is None:
        return evaluate_with_robot(pol, objects, config, seeds, categories, advance)
    try:
        recorder = RobotRecorder(record, robot, {"command": "eval", "backend": backend, "grasp": grasp, "profile": profile})
    except (RobotRecordingError, OSError) as exc:
        typer.echo(f"error: --record: {exc}", err=True)
        raise typer.Exit(2) from None
    with recorder:
        return evaluate_with_robot(pol, objects, config, seeds, categories, advance, recorder)
