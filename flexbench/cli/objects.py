"""CLI: objects (placeholder until its issue lands; replaced by the real command)."""

import typer

def validate() -> None:
    """Not implemented yet."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)


def list_objects() -> None:
    """Not implemented yet."""
    typer.echo("not implemented yet", err=True)
    raise typer.Exit(2)


