"""`flexbench train`: train a force-space policy (TD3 as in FLEX, or PPO through rsl-rl-lib) into a run folder.

The options derive from the config dataclasses: a few everyday ones are typer shortcuts (their defaults are
TrainConfig's), and every field of EnvConfig, TD3Config and PPOConfig is an option too, parsed by tyro from the
dataclasses themselves (`--td3.lr 3e-4`, `--ppo.num-learning-epochs 8`, `--env.episode-steps 100`). `--config FILE`
(YAML or JSON, any subset of TrainConfig's fields, nested as in the run card's "config") is read first; dotted
options override it and the shortcuts override both. The resolved config is written to the run card.
"""

from __future__ import annotations

from dataclasses import field, make_dataclass
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from flexbench.cli import require_backend
from flexbench.cli.evaluate import PROFILE_HELP, profile_id

CONFIG_HELP_EPILOG = (
    "Every EnvConfig, TD3Config and PPOConfig field is an option as well, e.g. --td3.lr 3e-4, --td3.hidden 256 256, "
    "--ppo.learning-rate 5e-4, --env.episode-steps 100; --help-config lists them all with their defaults. "
    "--config FILE.yaml reads a TrainConfig first (options override it)."
)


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


def tunable_groups() -> type:
    """The dataclass tyro parses the dotted options from: TrainConfig's env, td3 and ppo groups."""
    from flexbench.envs.force_space import EnvConfig
    from flexbench.learn.ppo import PPOConfig
    from flexbench.learn.td3 import TD3Config

    return make_dataclass("Tunables", [(name, cls, field(default_factory=cls)) for name, cls in (
        ("env", EnvConfig), ("td3", TD3Config), ("ppo", PPOConfig))])  # real types: tyro reads the annotations


def show_config_help(value: bool) -> None:
    if value:
        import tyro

        tyro.cli(tunable_groups(), args=["--help"], prog="flexbench train [OPTIONS]")


def read_config_file(path: Path) -> dict[str, Any]:
    """A TrainConfig dict from YAML or JSON (JSON is YAML); an unreadable file is a usage error (exit 2)."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise typer.BadParameter(f"{path}: not a readable YAML/JSON config ({' '.join(str(exc).split())})",
                                 param_hint="--config") from None
    if not isinstance(data, dict):
        raise typer.BadParameter(f"{path}: expected a mapping of TrainConfig fields", param_hint="--config")
    return data


def build_config(base: dict[str, Any], dotted: list[str], shortcuts: dict[str, Any]) -> Any:
    """TrainConfig from a config-file dict, then the dotted tyro options, then the typer shortcuts."""
    import dataclasses

    import tyro

    from flexbench.learn.train import TrainConfig

    config = TrainConfig.from_dict(base)
    if dotted:
        groups = tunable_groups()
        parsed = tyro.cli(groups, args=dotted, default=groups(env=config.env, td3=config.td3, ppo=config.ppo),
                          prog="flexbench train [OPTIONS]")
        config = dataclasses.replace(config, env=parsed.env, td3=parsed.td3, ppo=parsed.ppo)
    env_fields = {"joint", "num_envs", "frame", "reward", "gravity", "profile"}
    top = {k: v for k, v in shortcuts.items() if v is not None and k not in env_fields and k != "updates_per_step"}
    env = {k: v for k, v in shortcuts.items() if v is not None and k in env_fields}
    config = dataclasses.replace(config, **top, env=dataclasses.replace(config.env, **env))
    if shortcuts.get("updates_per_step") is not None:
        config.td3 = dataclasses.replace(config.td3, updates_per_step=shortcuts["updates_per_step"])
    return config


def train(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--out", help="Run folder (run card, policy.pt, checkpoint.pt, learning curve).")],
    config_file: Annotated[Optional[Path], typer.Option("--config", help="A TrainConfig as YAML or JSON (e.g. a run card's \"config\"), read before the other options.")] = None,
    backend: Annotated[Optional[str], typer.Option("--backend", help="Simulator of the training env (a registered backend: mujoco, sapien, pybullet, or a plugin). Default: mujoco.")] = None,
    joint: Annotated[Optional[JointChoice], typer.Option("--joint", help="Joint type to learn (revolute runs the yaw curriculum). Default: prismatic.")] = None,
    algo: Annotated[Optional[AlgoChoice], typer.Option("--algo", help="td3 (the paper's) or ppo (rsl-rl-lib). Default: td3.")] = None,
    envs: Annotated[Optional[int], typer.Option("--envs", min=1, help="Parallel env slots (= --env.num-envs). Default: 24.")] = None,
    seed: Annotated[Optional[int], typer.Option("--seed", min=0, help="Random seed. Default: 0.")] = None,
    objects: Annotated[Optional[str], typer.Option("--objects", help="Training objects: a split of the default manifest (train), MANIFEST:SPLIT, a manifest file, or object folder(s).")] = None,
    frame: Annotated[Optional[FrameChoice], typer.Option("--frame", help="State/action frame: axis-aligned (yaw-equivariant) or the paper's world frame. Default: axis.")] = None,
    reward: Annotated[Optional[RewardChoice], typer.Option("--reward", help="The paper's reward or the authors' coded one. Default: paper.")] = None,
    max_steps: Annotated[Optional[int], typer.Option("--max-steps", min=1, help="Stop after this many env steps (transitions). Default: 2000000.")] = None,
    max_time: Annotated[Optional[float], typer.Option("--max-time", min=0, help="Stop after this many seconds of wall time (0: no limit). Default: 0.")] = None,
    checkpoint_every: Annotated[Optional[float], typer.Option("--checkpoint-every", min=0, help="Checkpoint every this many seconds (0: off). Default: 30.")] = None,
    checkpoint_every_steps: Annotated[Optional[int], typer.Option("--checkpoint-every-steps", min=0, help="Also checkpoint every this many env steps (0: off). Default: 0.")] = None,
    threads: Annotated[Optional[int], typer.Option("--threads", min=1, help="torch threads (1: the simulator shares the process; more only helps on an idle machine). Default: 1.")] = None,
    updates_per_step: Annotated[Optional[float], typer.Option("--updates-per-step", min=0.0, help="TD3 gradient steps per batched env step (= --td3.updates-per-step; the authors' code: about 1 per 24 transitions). Default: 1.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --out from its last checkpoint (its stored config is used; --max-steps/--max-time apply).")] = False,
    gravity: Annotated[Optional[bool], typer.Option("--gravity/--no-gravity", help="Gravity in the training env (the authors' code: off). Default: no-gravity.")] = None,
    profile: Annotated[Optional[str], typer.Option("--profile", help=f"{PROFILE_HELP} (= --env.profile) Default: matched.")] = None,
    help_config: Annotated[bool, typer.Option("--help-config", is_eager=True, callback=show_config_help, help="List every --env.*, --td3.* and --ppo.* option with its default, and exit.")] = False,
) -> None:
    """Train until chi >= 0.75 over the last 100 episodes (at the last curriculum stage), or a step/time limit.

    Exit codes: 0 the run finished (converged or at its limit; see the printed status), 2 bad input, 130 interrupted
    (the state was checkpointed: continue with --resume)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from flexbench.learn import interrupt
    from flexbench.learn.train import Trainer

    console = Console(stderr=True)
    shortcuts = dict(backend=backend, algo=algo.value if algo else None, objects=objects, seed=seed,
                     max_steps=max_steps, max_time_s=max_time, checkpoint_every_s=checkpoint_every,
                     checkpoint_every_steps=checkpoint_every_steps, threads=threads, joint=joint.value if joint else None,
                     num_envs=envs, frame=frame.value if frame else None, reward=reward.value if reward else None,
                     gravity=gravity, updates_per_step=updates_per_step,
                     profile=profile_id(profile) if profile is not None else None)
    config = build_config(read_config_file(config_file) if config_file else {}, list(ctx.args), shortcuts)
    require_backend(config.backend)
    interrupt.install()  # Ctrl-C and `kill` checkpoint the training run (flexbench.learn.interrupt)
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(bar_width=20), TextColumn("{task.completed:>9,.0f} steps"),
        TextColumn("{task.fields[rate]:>6,.0f}/s  chi {task.fields[chi]:.3f}  success {task.fields[success]:.2f}"
                   "  stage {task.fields[stage]}"),
        TimeElapsedColumn(), console=console,
    )
    task = progress.add_task(f"{config.algo} {config.env.joint[:3]}/{config.backend}", total=config.max_steps,
                             rate=0.0, chi=float("nan"), success=float("nan"), stage="-")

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
    except OSError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    state = "converged" if result.converged else f"stopped ({result.status}), not converged"
    console.print(
        f"{state}: {result.env_steps:,} env steps in {result.wall_time_s:.1f} s, chi {result.chi:.3f}, "
        f"success {result.success:.2f}, curriculum stage {result.stage + 1}; run folder {result.run_dir}"
    )
