"""`flexbench objects generate`: write procedural objects in the PartNet-Mobility folder format."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer


class CategoryChoice(str, Enum):
    cabinet = "cabinet"
    trashcan = "trashcan"
    microwave = "microwave"
    dishwasher = "dishwasher"


def generate(
    category: Annotated[CategoryChoice, typer.Option("--category", help="cabinet and trashcan are prismatic (drawer, pull-out bin); microwave and dishwasher revolute (side- and bottom-hinged door).")],
    out: Annotated[Path, typer.Option("--out", help="Folder to write <category>_s<seed>_<index>/ object folders into.")],
    n: Annotated[int, typer.Option("--n", min=1, help="Number of objects.")] = 1,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed; the same seed and index give identical bytes.")] = 0,
    start_index: Annotated[int, typer.Option("--start-index", min=0, help="Index of the first object (objects start_index .. start_index+n-1).")] = 0,
) -> None:
    """Generate N objects of one category; each folder is a pure function of (category, seed, index).

    Exit code 0 on success, 2 on bad input (an existing folder that was not generated is never replaced)."""
    from rich.console import Console
    from rich.progress import Progress

    from flexbench.objects.generate import GenerateError, generate_objects

    console = Console(stderr=True)
    try:
        with Progress(console=console, transient=True, disable=n < 20) as progress:
            task = progress.add_task(f"generating {category.value}", total=n)
            paths = generate_objects(category.value, n, seed, out, start_index, lambda _: progress.advance(task))
    except (GenerateError, OSError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"wrote {len(paths)} {category.value} object(s) to {out}: {paths[0].name} .. {paths[-1].name}")
