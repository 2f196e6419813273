"""`flexbench benchmark`: train, evaluate on every backend, record, and tabulate: what `make demo` runs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def benchmark(
    out: Annotated[Path, typer.Option("--out", help="Output folder (reused: finished training runs are kept).")] = Path("runs/benchmark"),
    quick: Annotated[bool, typer.Option("--quick", help="A smaller run: fewer evaluation trials and seeds, shorter training cap.")] = False,
    train_backends: Annotated[str, typer.Option("--train-backends", help="Comma-separated training backends.")] = "mujoco",
    eval_backends: Annotated[str, typer.Option("--eval-backends", help="Comma-separated evaluation backends.")] = "mujoco,sapien,pybullet",
    joints: Annotated[str, typer.Option("--joints", help="Joint types to train, comma-separated: prismatic and/or revolute.")] = "prismatic,revolute",
    frames: Annotated[str, typer.Option("--frames", help="State frames to train, comma-separated: axis (flexbench) and/or world (the paper).")] = "axis",
    seeds: Annotated[int, typer.Option("--seeds", min=1, help="Training seeds per backend and joint type.")] = 1,
    trials: Annotated[int | None, typer.Option("--trials", min=1, help="Evaluation episodes per object per seed.")] = None,
    eval_seeds: Annotated[int | None, typer.Option("--eval-seeds", min=1, help="Evaluation seeds per policy and backend.")] = None,
    max_train_time: Annotated[float | None, typer.Option("--max-train-time", min=1.0, help="Wall-time cap (s) of each training run.")] = None,
    max_train_steps: Annotated[int | None, typer.Option("--max-train-steps", min=1, help="Env-step cap of each training run.")] = None,
    record: Annotated[bool, typer.Option("--record/--no-record", help="Record every evaluation episode to MCAP.")] = True,
    profile: Annotated[str, typer.Option("--profile", help="Physics profiles, comma-separated (matched, randomized, native): every policy is evaluated under each and trained under each but native.")] = "matched",
) -> None:
    """The whole FLEX pipeline on the bundled objects: train prismatic and revolute policies, evaluate them and the
    random, constant and analytic baselines on every backend under every --profile, record to MCAP, write the
    transfer matrices and leaderboard, print a summary.

    Re-running with the same --out resumes: finished training runs are kept, interrupted ones continue from their
    checkpoints.

    Exit codes: 0 done, 2 bad input, 130 interrupted (re-run to resume)."""
    import dataclasses
    import time

    from rich.console import Console
    from rich.markdown import Markdown
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from flexbench.backends import BackendError, available_backends
    from flexbench.learn import interrupt
    from flexbench.leaderboard import aggregate, read_raw, to_markdown
    from flexbench.pipeline import PipelineConfig, episodes_total, run_pipeline
    from flexbench.profiles import PROFILE_NAMES
    from flexbench.runs import PolicyError
    from flexbench.objects.mesh import ObjectError
    from flexbench.objects.splits import SplitError, load_split
    from flexbench.cli.transfer import matrix_table
    from flexbench.transfer import transfer_matrix

    def names(text: str, option: str) -> tuple[str, ...]:
        chosen = tuple(b.strip() for b in text.split(",") if b.strip())
        unknown = [b for b in chosen if b not in available_backends()]
        if not chosen or unknown:
            typer.echo(f"error: {option}: unknown backend(s) {unknown or text!r}; installed: {', '.join(available_backends())}", err=True)
            raise typer.Exit(2)
        return chosen

    def choices(text: str, option: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
        chosen = tuple(c.strip() for c in text.split(",") if c.strip())
        if not chosen or set(chosen) - set(allowed):
            typer.echo(f"error: {option}: expected {' and/or '.join(allowed)}, got {text!r}", err=True)
            raise typer.Exit(2)
        return chosen

    config = PipelineConfig(train_backends=names(train_backends, "--train-backends"),
                            eval_backends=names(eval_backends, "--eval-backends"), seeds=seeds, record=record,
                            joints=choices(joints, "--joints", ("prismatic", "revolute")),
                            frames=choices(frames, "--frames", ("axis", "world")),
                            profiles=choices(profile, "--profile", PROFILE_NAMES))
    if quick:
        config = config.quick()
    config = dataclasses.replace(config, trials=trials or config.trials, eval_seeds=eval_seeds or config.eval_seeds,
                                 max_train_time_s=max_train_time or config.max_train_time_s,
                                 max_train_steps=max_train_steps or config.max_train_steps)
    console = Console()
    interrupt.install()  # Ctrl-C and `kill` checkpoint the training run (flexbench.learn.interrupt)
    t0 = time.perf_counter()
    try:
        test_joints = [e.joint_type for e in load_split(config.manifest, config.test_split)]
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                   TimeElapsedColumn())
        with Progress(*columns, console=console, transient=True) as progress:
            tasks: dict[str, int] = {}

            def on_train(label: str, row: dict[str, float]) -> None:
                if label not in tasks:
                    tasks[label] = progress.add_task(label, total=config.max_train_steps, info="")
                progress.update(tasks[label], completed=row["env_steps"],
                                info=f"chi {row['chi']:.2f}  {row['steps_per_s']:.0f} steps/s")

            ev = progress.add_task("evaluate on every backend", total=episodes_total(config, test_joints), info="")
            trained, rows = run_pipeline(config, out, on_train=on_train, on_episodes=lambda n: progress.advance(ev, n))
            if interrupt.requested.is_set():  # a Ctrl-C during evaluation whose KeyboardInterrupt was swallowed
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        typer.echo(f"interrupted: training state checkpointed in {out}/train; re-run the same command to resume", err=True)
        raise typer.Exit(130) from None
    except (SplitError, ObjectError, PolicyError, BackendError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None

    table = Table(title="training (TD3, force space, no robot)")
    for c in ("run", "converged", "chi (last 100)", "env steps", "wall s"):
        table.add_column(c, justify="left" if c == "run" else "right")
    for t in trained:
        table.add_row(t.run_dir.name, "yes" if t.converged else "no", f"{t.chi:.3f}", str(t.env_steps), f"{t.wall_time_s:.1f}")
    console.print(table)
    console.print(matrix_table(transfer_matrix(rows), f"transfer: success on split {config.test_split!r}, yaw uniform in (-pi, pi)"))
    console.print(Markdown(to_markdown(aggregate(read_raw([out / "results"])))))
    console.print(f"benchmark done in {time.perf_counter() - t0:.0f} s; outputs in {out}/ (train/, recordings/, results/, leaderboard/)")
