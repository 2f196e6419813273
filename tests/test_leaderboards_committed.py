"""The committed leaderboard regenerates byte for byte from its committed raw results (one documented command:
`flexbench leaderboard --results leaderboards/raw --out leaderboards`), and is the full run it claims to be."""

import csv
from pathlib import Path

from typer.testing import CliRunner

from flexbench.cli.main import app

ROOT = Path(__file__).resolve().parents[1] / "leaderboards"
OUTPUTS = ("leaderboard.csv", "leaderboard.md", "leaderboard.png", "transfer_matrix.md", "transfer_matrix.png")


def test_committed_leaderboard_regenerates_byte_for_byte(tmp_path):
    res = CliRunner().invoke(app, ["leaderboard", "--results", str(ROOT / "raw"), "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    for name in OUTPUTS:
        assert (tmp_path / name).read_bytes() == (ROOT / name).read_bytes(), f"{name} differs from its raw results"
    robot_tables = sorted(p.name for p in tmp_path.glob("robot_*"))  # present when the raw results have robot rows
    assert robot_tables == sorted(p.name for p in ROOT.glob("robot_*")), "robot tables differ from the raw results"
    for name in robot_tables:
        assert (tmp_path / name).read_bytes() == (ROOT / name).read_bytes(), f"{name} differs from its raw results"


def test_committed_raw_results_are_a_full_run():
    with open(ROOT / "raw" / "results_raw.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["schema_version"] for r in rows} == {"2"}
    flex = [r for r in rows if r["method"].startswith("flex")]
    assert {r["train_backend"] for r in flex} == {"mujoco", "sapien", "pybullet"}
    assert {r["eval_backend"] for r in rows} == {"mujoco", "sapien", "pybullet"}
    assert {r["profile"] for r in rows} == {"matched", "randomized", "native"}
    for backend in ("mujoco", "sapien", "pybullet"):
        for trained_under in ("matched", "randomized"):
            runs = {r["run_id"] for r in flex if r["train_backend"] == backend and r["train_profile"] == trained_under}
            assert len(runs) == 2 * 3, f"{backend}, {trained_under}: expected 3 seeds x 2 joint types, got {sorted(runs)}"
    assert {r["method"] for r in rows} == {"flex", "random", "constant", "analytic"}


def test_readme_shows_the_committed_transfer_matrix():
    readme = (ROOT.parent / "README.md").read_text(encoding="utf-8")
    assert (ROOT / "transfer_matrix.md").read_text(encoding="utf-8") in readme


def test_readme_shows_the_committed_native_physics_table():
    readme = (ROOT.parent / "README.md").read_text(encoding="utf-8")
    table = (ROOT / "native_physics.md").read_text(encoding="utf-8")
    assert table in readme
    assert {line.split("|")[1].strip() for line in table.splitlines()[2:]} == {"mujoco", "sapien", "pybullet"}


def test_committed_robot_results_cover_table_ii_and_the_transfer_cube():
    with open(ROOT / "raw" / "robots" / "results_raw.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    backends, robots = {"mujoco", "sapien", "pybullet"}, {"panda", "ur5e", "kinova3"}
    table2 = {(rb, cat, b, p) for rb in robots for cat in ("cabinet", "trashcan", "microwave", "dishwasher")
              for b in backends for p in ("matched", "randomized", "native")}
    for method in ("flex", "random", "constant", "analytic"):
        own = [r for r in rows if r["method"] == method and r["train_backend"] in (r["eval_backend"], "none")]
        assert {(r["robot"], r["object_category"], r["eval_backend"], r["profile"]) for r in own} == table2, method
    cube = [r for r in rows if r["method"] == "flex" and r["profile"] == "matched"]
    runs: dict = {}
    for r in cube:
        runs.setdefault((r["train_backend"], r["eval_backend"], r["robot"], r["joint_type"]), set()).add(r["run_id"])
    assert set(runs) == {(a, b, rb, j) for a in backends for b in backends for rb in robots
                         for j in ("prismatic", "revolute")}
    assert all(len(ids) == 3 for ids in runs.values()), "every cube cell: 3 training runs"


def test_readme_shows_the_committed_robot_tables():
    readme = (ROOT.parent / "README.md").read_text(encoding="utf-8")
    table2 = (ROOT / "robot_table2.md").read_text(encoding="utf-8")
    matched = [s for s in table2.split("### ") if ", profile matched, grasp mode grasp" in s]
    assert len(matched) == 3 and all(s.strip() in readme for s in matched)
    assert "robot_transfer_cube_panda_grasp.png" in readme and "robot_failures.png" in readme
