"""The `flexbench` command line. Each command lives in its own module; heavy imports happen inside commands."""

from __future__ import annotations

import typer


def require_backend(name: str) -> str:
    """`name` if a backend is registered under it (any plugin of the `flexbench.backends` group), else exit 2."""
    from flexbench.backends import BackendError, load_backend

    try:
        load_backend(name)
    except BackendError as exc:
        typer.echo(f"error: --backend: {exc}", err=True)
        raise typer.Exit(2) from None
    return name
