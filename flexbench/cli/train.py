"""`flexbench train`: train a force-space policy (TD3 as in FLEX, or PPO through rsl-rl-lib) into a run folder."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from flexbench.cli import require_backend


class JointChoice(str, Enum):
    prismatic = "prismatic"
    revolute = "revolute"


class AlgoChoice(str, Enum):
    td3 = "td3"
    ppo = "ppo"


class FrameChoice(str, Enum):
    axis = "axis"
    world = "world"


class RewardChoice(str, Enum):
    paper = "paper"
    flex_code = "flex-code"


def train(
    out: Annotated[Path, typer.Option("--out", help="Run folder (run card, policy.pt, checkpoint.pt, learning curve).")],
    backend: Annotated[str, typer.Option("--backend", help="Simulator of the training env (a registered backend: mujoco, sapien, pybullet, or a plugin).")] = "mujoco",
    joint: Annotated[JointChoice, typer.Option("--joint", help="Joint type to learn (revolute runs the yaw curriculum).")] = JointChoice.prismatic,
    algo: Annotated[AlgoChoice, typer.Option("--algo", help="td3 (the paper's) or ppo (rsl-rl-lib).")] = AlgoChoice.td3,
    envs: Annotated[int, typer.Option("--envs", min=1, help="Parallel env slots.")] = 24,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed.")] = 0,
    objects: Annotated[str, typer.Option("--objects", help="Training objects: a split of the default manifest (train), MANIFEST:SPLIT, a manifest file, or object folder(s).")] = "train",
    frame: Annotated[FrameChoice, typer.Option("--frame", help="State/action frame: axis-aligned (yaw-equivariant) or the paper's world frame.")] = FrameChoice.axis,
    reward: Annotated[RewardChoice, typer.Option("--reward", help="The paper's reward or the authors' coded one.")] = RewardChoice.paper,
    max_steps: Annotated[int, typer.Option("--max-steps", min=1, help="Stop after this many env steps (transitions).")] = 2_000_000,
    max_time: Annotated[float, typer.Option("--max-time", min=0, help="Stop after this many seconds of wall time (0: no limit).")] = 0.0,
    checkpoint_every: Annotated[float, typer.Option("--checkpoint-every", min=0, help="Checkpoint every this many seconds (0: off).")] = 30.0,
    checkpoint_every_steps: Annotated[int, typer.Option("--checkpoint-every-steps", min=0, help="Also checkpoint every this many env steps (0: off).")] = 0,
    threads: Annotated[int, typer.Option("--threads", min=1, help="torch threads (1: the simulator shares the process; more only helps on an idle machine).")] = 1,
    updates_per_step: Annotated[float, typer.Option("--updates-per-step", min=0.0, help="TD3 gradient steps per batched env step (the authors' code: about 1 per 24 transitions).")] = 1.0,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --out from its last checkpoint (its stored config is used; --max-steps/--max-time apply).")] = False,
    gravity: Annotated[bool, typer.Option("--gravity/--no-gravity", help="Gravity in the training env (the authors' code: off).")] = False,
) -> None:
    """Train until chi >= 0.75 over the last 100 episodes (at the last curriculum stage), or a step/time limit.

    Exit codes: 0 the run finished (converged or at its limit; see the printed status), 2 bad input, 130 interrupted
    (the state was checkpointed: continue with --resume)."""
    import signal

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from flexbench.backends import BackendError
    from flexbench.envs.force_space import EnvConfig, EnvConfigError
    from flexbench.learn.run import RunError
    from flexbench.learn.td3 import TD3Config
    from flexbench.learn.train import TrainConfig, Trainer
    from flexbench.objects.mesh import ObjectError
    from flexbench.objects.splits import SplitError

    console = Console(stderr=True)
    require_backend(backend)
    config = TrainConfig(
        backend=backend, algo=algo.value, objects=objects, seed=seed, max_steps=max_steps, max_time_s=max_time,
        checkpoint_every_s=checkpoint_every, checkpoint_every_steps=checkpoint_every_steps, threads=threads,
        env=EnvConfig(joint=joint.value, num_envs=envs, frame=frame.value, reward=reward.value, gravity=gravity),
        td3=TD3Config(updates_per_step=updates_per_step),
    )
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # a `kill` checkpoints like Ctrl-C
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(bar_width=20), TextColumn("{task.completed:>9,.0f} steps"),
        TextColumn("{task.fields[rate]:>6,.0f}/s  chi {task.fields[chi]:.3f}  success {task.fields[success]:.2f}"
                   "  stage {task.fields[stage]}"),
        TimeElapsedColumn(), console=console,
    )
    task = progress.add_task(f"{algo.value} {joint.value[:3]}/{backend}", total=max_steps, rate=0.0, chi=float("nan"),
                             success=float("nan"), stage="-")

    def show(row: dict[str, float]) -> None:
        progress.update(task, completed=row["env_steps"], rate=row["steps_per_s"], chi=row["chi"],
                        success=row["success"], stage=f"{int(row['stage']) + 1}/{len(trainer.config.curriculum.stages)}")

    try:
        with console.status("loading objects and building the env ..."):
            trainer = Trainer(config, out, resume=resume, progress=show)
        if resume:
            console.print(f"resuming {out} at {trainer.env.env_steps:,} env steps")
        progress.update(task, total=trainer.config.max_steps, completed=trainer.env.env_steps)
        with progress:
            result = trainer.run()
    except KeyboardInterrupt:
        console.print(f"interrupted: checkpoint written to {out}; continue with --resume")
        raise typer.Exit(130) from None
    except (RunError, BackendError, EnvConfigError, ObjectError, SplitError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    state = "converged" if result.converged else f"stopped ({result.status}), not converged"
    console.print(
        f"{state}: {result.env_steps:,} env steps in {result.wall_time_s:.1f} s, chi {result.chi:.3f}, "
        f"success {result.success:.2f}, curriculum stage {result.stage + 1}; run folder {result.run_dir}"
    )
