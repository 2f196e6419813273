"""Entry point of the `flexbench` command: registers every subcommand (see `flexbench --help`)."""

from __future__ import annotations

import sys

import typer

from flexbench.cli import (
    backends,
    benchmark,
    dataset,
    estimate,
    evaluate,
    generate,
    leaderboard,
    objects,
    record,
    train,
    transfer,
)

app = typer.Typer(
    help="flexbench: force-space manipulation of articulated objects on MuJoCo, SAPIEN and PyBullet.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

objects_app = typer.Typer(help="Make, check and list PartNet-Mobility-format objects.", no_args_is_help=True)
objects_app.command("generate")(generate.generate)
objects_app.command("validate")(objects.validate)
objects_app.command("list")(objects.list_objects)
app.add_typer(objects_app, name="objects")

dataset_app = typer.Typer(help="Inspect, check and repair MCAP recordings.", no_args_is_help=True)
dataset_app.command("info")(dataset.info)
dataset_app.command("validate")(dataset.validate)
dataset_app.command("recover")(dataset.recover)
app.add_typer(dataset_app, name="dataset")

app.command("backends")(backends.backends)
app.command("train")(train.train)
app.command("eval")(evaluate.evaluate)
app.command("estimate")(estimate.estimate)
app.command("record")(record.record)
app.command("export")(record.export)
app.command("transfer")(transfer.transfer)
app.command("leaderboard")(leaderboard.leaderboard)
app.command("benchmark")(benchmark.benchmark)


def main() -> None:
    """Run the CLI; exit codes: 0 success, 1 a check failed, 2 bad input or usage."""
    sys.exit(app())


if __name__ == "__main__":
    main()
