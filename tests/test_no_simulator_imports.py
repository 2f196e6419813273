"""The core never imports a simulator; tests and benchmarks reach simulators only through the backends.

Every `import`, `from ... import` and `importlib.import_module("...")` / `__import__("...")` with a literal name
is read from the AST of each .py file. A simulator module may be imported only inside its own backend package
(backends/flexbench_<sim>/) and its own backend test (tests/test_backend_<sim>.py), which inspects the
simulator's model directly; flexbench/ imports neither simulators nor backend packages (it uses the registry).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("mujoco", "pybullet", "sapien")
# Top-level simulator module -> the backend allowed to use it.
SIMULATOR_OF = {"mujoco": "mujoco", "robosuite": "mujoco", "sapien": "sapien", "mani_skill": "sapien", "pybullet": "pybullet"}


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, top-level module name) of every absolute import in `path`, literal dynamic imports included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif (
            isinstance(node, ast.Call)
            and (getattr(node.func, "attr", None) == "import_module" or getattr(node.func, "id", None) == "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value))
    return sorted(((line, name.split(".")[0]) for line, name in found), key=lambda item: item[0])


def simulator(module: str) -> str | None:
    """The backend a top-level module belongs to when it is a simulator (pybullet_data etc. count as pybullet)."""
    if module.startswith("pybullet"):
        return "pybullet"
    return SIMULATOR_OF.get(module)


def allowed_simulator(path: Path) -> str | None:
    """The one simulator `path` may import: its backend package's, or its backend test's; None elsewhere."""
    rel = path.relative_to(ROOT)
    if rel.parts[0] == "backends" and rel.parts[1].startswith("flexbench_"):
        return rel.parts[1].removeprefix("flexbench_")
    if rel.parts[0] == "tests" and rel.stem.startswith("test_backend_"):
        name = rel.stem.removeprefix("test_backend_")
        return name if name in BACKENDS else None
    return None


def violations(folder: str, forbid_backend_packages: bool = False) -> list[str]:
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        for line, module in imported_modules(path):
            sim = simulator(module)
            if sim is not None and sim != allowed_simulator(path):
                found.append(f"{path.relative_to(ROOT)}:{line}: imports simulator module {module!r}")
            if forbid_backend_packages and module in {f"flexbench_{b}" for b in BACKENDS}:
                found.append(f"{path.relative_to(ROOT)}:{line}: imports backend package {module!r} (use the registry)")
    return found


def test_core_package_imports_no_simulator_and_no_backend_package() -> None:
    assert list((ROOT / "flexbench").rglob("*.py")), "flexbench/ has no Python files to check"
    assert violations("flexbench", forbid_backend_packages=True) == []


@pytest.mark.parametrize("folder", ["tests", "benchmarks", "backends"])
def test_simulators_are_reached_only_through_their_backend(folder: str) -> None:
    assert violations(folder) == []


def test_the_scanner_sees_every_kind_of_import(tmp_path: Path) -> None:
    source = tmp_path / "sample.py"
    source.write_text(
        "import os, mujoco.viewer\nfrom sapien import physx\nfrom . import local\nimport importlib\n"
        "importlib.import_module('pybullet_data')\n__import__('robosuite')\n"
    )
    modules = [module for _, module in imported_modules(source)]
    assert modules == ["os", "mujoco", "sapien", "importlib", "pybullet_data", "robosuite"]
    assert [simulator(m) for m in modules] == [None, "mujoco", "sapien", None, "pybullet", "mujoco"]
