"""`flexbench render`: a picture (PNG) or a video (MP4) of one object on one backend, optionally while a policy acts,
or (`--robot`) of one robot executor trial: grasp, probe, then the policy through the arm."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from flexbench.cli import require_backend


def render(
    object: Annotated[Path, typer.Option("--object", help="An object folder (PartNet-Mobility format).")],
    out: Annotated[Path, typer.Option("--out", help="FILE.png (the last frame) or FILE.mp4 (every frame, 20 fps).")],
    backend: Annotated[str, typer.Option("--backend", help="Simulator backend: mujoco, sapien or pybullet.")] = "mujoco",
    policy: Annotated[Optional[str], typer.Option("--policy", help="A baseline (random, constant, analytic), module:callable or a training run folder; without it, one still picture (with --robot: analytic).")] = None,
    robot: Annotated[Optional[str], typer.Option("--robot", help="Picture one robot executor trial (panda, ur5e or kinova3): grasp, probe, then --policy through the arm, --steps policy steps at most.")] = None,
    frame: Annotated[Optional[int], typer.Option("--frame", min=0, help="With --robot and a .png: the control step to picture (default: the trial's last state).")] = None,
    every: Annotated[int, typer.Option("--every", min=1, help="With --robot and a .mp4: one frame every K control steps (the video plays at 20/K fps: real time).")] = 1,
    joint: Annotated[Optional[str], typer.Option("--joint", help="Target joint type (prismatic or revolute; default: the loader's choice).")] = None,
    scale: Annotated[Optional[float], typer.Option("--scale", help="Object scale (default: the loader's).")] = None,
    steps: Annotated[int, typer.Option("--steps", min=1, help="Episode length in 0.05 s control steps.")] = 100,
    open_fraction: Annotated[float, typer.Option("--open", min=0.0, max=0.79, help="Initial opening, as a fraction of the joint range.")] = 0.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the episode (yaw, force point) and a random policy.")] = 0,
    width: Annotated[int, typer.Option("--width", min=16, help="Image width in pixels.")] = 320,
    height: Annotated[int, typer.Option("--height", min=16, help="Image height in pixels.")] = 240,
) -> None:
    """Render one object with the backend's own renderer through the shared camera (flexbench.render).

    Exit code 0 on success, 1 when this machine cannot render (the message says what to install), 2 on bad input."""
    from rich.console import Console
    from rich.progress import Progress

    from flexbench.objects.loader import load_object
    from flexbench.render import RenderError, episode_frames, robot_episode_frames, save_frames

    require_backend(backend)
    if out.suffix.lower() not in (".png", ".mp4"):
        typer.echo(f"error: --out: expected a .png or .mp4 file name, got {out}", err=True)
        raise typer.Exit(2)
    if out.suffix.lower() == ".mp4" and policy is None and robot is None:
        typer.echo("error: --out: a video needs --policy (random, analytic or a run folder)", err=True)
        raise typer.Exit(2)
    if frame is not None and (robot is None or out.suffix.lower() != ".png"):
        typer.echo("error: --frame: pictures one step of a robot trial; it needs --robot and a .png --out", err=True)
        raise typer.Exit(2)
    if robot is not None:
        from flexbench.robots import RobotError, robot as robot_description

        try:
            robot_description(robot)
        except RobotError as exc:
            typer.echo(f"error: --robot: {exc}", err=True)
            raise typer.Exit(2) from None
    obj = load_object(object, joint_type=joint, scale=scale)
    video = out.suffix.lower() == ".mp4"
    try:
        with Progress(transient=True, console=Console(stderr=True)) as bar:
            if robot is None:
                task = bar.add_task(f"rendering on {backend}", total=1 if policy is None else steps + 1)
                frames = episode_frames(backend, obj, policy, steps, seed, open_fraction, width, height,
                                        progress=lambda: bar.advance(task))
                fps, what = 20.0, ""
            else:
                task = bar.add_task(f"{robot} trial on {backend}", total=None)
                frames, ran, failure = robot_episode_frames(
                    backend, obj, robot, policy or "analytic", steps, seed, width, height,
                    every if video else None, None if video else frame, progress=lambda: bar.advance(task))
                fps, what = 20.0 / every, f" ({robot} trial: {ran} control steps, {failure or 'success'})"
        save_frames(out, frames, fps=fps)
    except RenderError as exc:
        typer.echo(f"error: {' '.join(str(exc).split())}", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"{out}: {len(frames)} frame(s) of {obj.name} on {backend}{what}")
