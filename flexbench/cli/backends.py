"""`flexbench backends`: the registered simulator backends, their simulator versions, and whether each imports."""

from __future__ import annotations

import json
from typing import Annotated

import typer


def backends(
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document instead of the table.")] = False,
) -> None:
    """List every backend registered under the `flexbench.backends` entry points: its simulator and version.

    Exit code 0 when every registered backend imports, 1 when one fails to."""
    from importlib.metadata import entry_points

    from rich.console import Console
    from rich.table import Table

    from flexbench.backends import ENTRY_POINT_GROUP, BackendError, load_backend

    rows = []
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name):
        try:
            rows.append({"name": ep.name, "entry_point": ep.value, "ok": True, "simulator": load_backend(ep.name).simulator_version()})
        except Exception as exc:  # any import-time failure of a backend is what this command reports
            error = str(exc) if isinstance(exc, BackendError) else f"{type(exc).__name__}: {exc}"
            rows.append({"name": ep.name, "entry_point": ep.value, "ok": False, "error": error})
    failed = [row["name"] for row in rows if not row["ok"]]
    if as_json:
        typer.echo(json.dumps({"ok": not failed, "backends": rows}, indent=2))
    else:
        table = Table("backend", "entry point", "simulator", "imports")
        for row in rows:
            table.add_row(row["name"], row["entry_point"], row.get("simulator", "-"), "[green]yes[/]" if row["ok"] else "[red]no[/]")
        console = Console()
        console.print(table if rows else f"no backends registered under the {ENTRY_POINT_GROUP!r} entry points")
        for row in rows:
            if not row["ok"]:
                console.print(f"[red]{row['name']}[/]: {row['error']}", soft_wrap=True, markup=True, highlight=False)
    if failed:
        raise typer.Exit(1)
