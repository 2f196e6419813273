"""CLI: benchmark (placeholder until its issue lands; replaced by the real command)."""

import typer

def benchmark() -> None:
    """Not implemented yet."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)


