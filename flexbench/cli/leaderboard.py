"""`flexbench leaderboard`: aggregate raw results into leaderboard.csv, a Markdown table and PNGs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def leaderboard(
    results: Annotated[list[Path], typer.Option("--results", help="results_raw.csv files or folders (searched recursively).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder for leaderboard.csv/.md/.png.")] = Path("leaderboards"),
) -> None:
    """Aggregate results_raw.csv rows over seeds: mean, std and a 95 % interval per method, backends, robot, category."""
    from rich.console import Console
    from rich.markdown import Markdown

    from flexbench.leaderboard import LeaderboardError, build, to_markdown

    console = Console()
    try:
        rows = build(results, out)
    except LeaderboardError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    console.print(Markdown(to_markdown(rows)))
    console.print(f"wrote {out / 'leaderboard.csv'} ({len(rows)} rows), leaderboard.md, leaderboard.png")
