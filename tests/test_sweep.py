"""flexbench sweep: grid and ids, bad input, resumption, crashes, and identical rows on the pool and on Ray."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import socket
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from mcap.reader import make_reader

from flexbench.cli.main import app
from flexbench.execution.recording import ROBOT_EPISODE_METADATA
from flexbench.evaluation.results import RESULTS_FILE, read_results
from flexbench.runs import git_commit
from flexbench.sweep import CELL_FILE, Cell, SweepError, check_ray_address, load_sweep, run_sweep

TESTS = Path(__file__).resolve().parent
TINY = {"eval_backends": ["mujoco"], "joint": "prismatic", "trials": 1, "episode_steps": 20, "num_envs": 4,
        "max_train_steps": 200, "test_split": "train"}
# Varying per run: wall time, date and hardware (the acceptance criterion's exceptions).
VARYING = {"wall_time_s", "date_utc", "hardware"}


def _write(tmp_path: Path, cells: dict, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"cells": {**TINY, **cells}}))
    return path


def _rows(path: Path) -> list[dict]:
    """The CSV's rows as written (text: an empty mean compares equal, where NaN would not), less VARYING."""
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in VARYING} for row in csv.DictReader(fh)]


def test_grid_expands_with_deterministic_ids_and_one_cell_per_baseline(tmp_path) -> None:
    path = _write(tmp_path, {"method": ["td3", "analytic"], "train_backend": ["mujoco", "pybullet"], "seed": [0, 1],
                             "eval_backends": [["mujoco"], ["mujoco", "sapien"]]})
    cells, out = load_sweep(path)
    assert out is None and len(cells) == 2 * 2 * 2 + 2 * 2  # analytic: train_backend 'none' for both backends
    assert {c.train_backend for c in cells if c.method == "analytic"} == {"none"}
    assert [c.id for c in cells] == [c.id for c in load_sweep(path)[0]]
    assert len({c.id for c in cells}) == len(cells)
    assert cells[0].id.startswith("td3_mujoco_prismatic_matched_s0_")
    robot = load_sweep(_write(tmp_path, {"method": "analytic", "robot": ["none", "panda"]}, "robots.yaml"))[0]
    assert [c.id.rsplit("_", 1)[0] for c in robot] == ["analytic_none_prismatic_matched_s0",
                                                        "analytic_none_panda_prismatic_matched_s0"]
    profiles = load_sweep(_write(tmp_path, {"method": "analytic", "robot": "panda",
                                            "profile": ["matched", "randomized", "native"]}, "profiles.yaml"))[0]
    assert [c.profile for c in profiles] == ["matched", "randomized", "native"]  # robot cells take every profile


@pytest.mark.parametrize("cells, message", [
    ({"learning_rate": 1e-3}, "unknown cell field(s) learning_rate"),
    ({"method": "sarsa"}, "method: expected td3, ppo"),
    ({"eval_backends": ["mujoco", "gazebo"]}, "unknown backend 'gazebo'"),
    ({"trials": "many"}, "trials: expected int"),
    ({"robot": "r2d2"}, "robot: expected none or one of"),
    ({"method": "td3", "train_profile": "windy"}, "train_profile: profile 'windy'"),
    ({"robot": "panda", "profile": "windy"}, "profile: profile 'windy'"),
])
def test_bad_cells_are_one_line_errors_naming_the_field(tmp_path, cells, message) -> None:
    path = _write(tmp_path, cells)
    with pytest.raises(SweepError, match=re.escape(message)):
        load_sweep(path)
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and result.output.count("\n") == 1 and str(path) in result.output
    assert not (tmp_path / "out").exists()


def test_a_ray_address_that_does_not_answer_is_refused_before_anything_runs(tmp_path) -> None:
    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(SweepError, match=f"nothing answers at 127.0.0.1:{port}"):
        check_ray_address(f"ray://127.0.0.1:{port}")
    result = CliRunner().invoke(app, ["sweep", str(_write(tmp_path, {"method": "analytic"})), "--out",
                                      str(tmp_path / "out"), "--ray-address", f"127.0.0.1:{port}"])
    assert result.exit_code == 2 and "nothing answers" in result.output and not (tmp_path / "out").exists()


def test_a_crashing_cell_fails_alone_after_a_retry_and_a_rerun_skips_the_done_cells(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("PYTHONPATH", str(TESTS))  # the cells' processes import the crashing policy from here
    path = _write(tmp_path, {"method": ["analytic", "_sweep_policies:crash", "constant"], "record": True})
    out = tmp_path / "out"
    events = []
    result = CliRunner().invoke(app, ["sweep", str(path), "--out", str(out), "--workers", "2"])
    assert result.exit_code == 1, result.output
    assert "1 failed cell(s)" in result.output and "2/3 cells done" in result.output
    rows = read_results(out / RESULTS_FILE)
    assert {r.method for r in rows} == {"analytic", "constant"}
    cells, _ = load_sweep(path)
    done = [c for c in cells if (out / "cells" / c.id / CELL_FILE).is_file()]
    assert all((out / "cells" / c.id / "recordings" / "mujoco.mcap").stat().st_size > 0 for c in done)
    stamp = {c.id: (out / "cells" / c.id / CELL_FILE).stat().st_mtime_ns for c in done}
    again = run_sweep(cells, out, workers=2, progress=lambda cell, event: events.append((cell.method, event)))
    assert sorted(again.skipped) == sorted(stamp) and len(again.failed) == 1
    assert list(again.failed.values()) == ["the cell's process died (exit code 3)"]
    assert ("_sweep_policies:crash", "retry") in events and ("_sweep_policies:crash", "failed") in events
    assert {c.id: (out / "cells" / c.id / CELL_FILE).stat().st_mtime_ns for c in done} == stamp  # not redone
    assert len(read_results(out / RESULTS_FILE)) == len(rows)  # nothing written was lost


def test_cells_of_one_training_share_one_training_run(tmp_path) -> None:
    path = tmp_path / "grids.yaml"
    path.write_text(yaml.safe_dump({"cells": [
        {**TINY, "method": "td3", "eval_backends": [["mujoco"], ["pybullet"]]},
        {**TINY, "method": "td3", "profile": "randomized", "train_profile": "matched"},
        {**TINY, "method": "analytic", "train_profile": "randomized"}]}))  # a baseline ignores train_profile
    cells, _ = load_sweep(path)
    assert len(cells) == 4 and len({c.training_id for c in cells if c.trained}) == 1
    assert cells[2].id.split("_")[3:5] == ["randomized", "matched-trained"] and cells[3].train_profile == ""
    result = run_sweep(cells, tmp_path / "out", workers=2)
    assert not result.failed and len(result.done) == 4
    assert [d.name for d in (tmp_path / "out" / "training").iterdir() if d.is_dir()] == [cells[0].training_id]
    rows = read_results(result.results)
    assert [(r.method, r.profile, r.train_profile, r.eval_backend) for r in rows] == [
        ("flex", "matched", "matched", "mujoco"), ("flex", "matched", "matched", "pybullet"),
        ("flex", "randomized", "matched", "mujoco"), ("analytic", "matched", "none", "mujoco")]


def test_a_recorded_robot_cell_writes_its_trials_to_mcap_beside_its_rows(tmp_path) -> None:
    cell = Cell(**{**TINY, "method": "analytic", "robot": "panda", "record": True, "trials": 2})
    result = run_sweep([cell], tmp_path / "out")
    assert not result.failed, result.failed
    (row,) = read_results(result.results)
    assert (row.robot, row.n_episodes) == ("panda", 2)
    with open(tmp_path / "out" / "cells" / cell.id / "recordings" / "mujoco.mcap", "rb") as f:
        metadata = [(m.name, m.metadata) for m in make_reader(f).iter_metadata()]
    trials = [m for name, m in metadata if name == ROBOT_EPISODE_METADATA]
    assert len(trials) == 2 and sum(bool(m["failure"]) for m in trials) == row.n_episodes - row.n_success
    assert any(m.get("sweep_cell") == cell.id and m.get("robot") == "panda" for _, m in metadata)


def test_an_interrupted_training_cell_resumes_from_its_checkpoint(tmp_path) -> None:
    cell = Cell(**{**TINY, "eval_backends": ("mujoco",), "max_train_steps": 400})
    out = tmp_path / "out"
    short = dataclasses.replace(cell, max_train_steps=200)
    folder = out / "training" / cell.training_id
    run_sweep([short], out)  # train 200 steps, then pretend the cell was killed before it finished
    (out / "training" / short.training_id).rename(folder)
    card = json.loads((folder / "run_card.json").read_text())
    card["status"] = "interrupted"
    (folder / "run_card.json").write_text(json.dumps(card))
    result = run_sweep([cell], out)
    card = json.loads((folder / "run_card.json").read_text())
    assert result.done == [cell.id] and not result.failed
    assert card["resumed_at_env_steps"] and card["resumed_at_env_steps"][0] >= 200 and card["env_steps"] >= 400


def test_twelve_cells_give_identical_rows_on_the_local_pool_and_on_local_ray(tmp_path) -> None:
    path = _write(tmp_path, {"method": ["td3", "analytic", "random", "constant"], "seed": [0, 1, 2],
                             "eval_backends": ["mujoco", "pybullet"]})
    cells, _ = load_sweep(path)
    assert len(cells) == 12
    commit = git_commit()  # once: other work may commit between the two runs
    pool = run_sweep(cells, tmp_path / "pool", workers=2, commit=commit)
    ray = run_sweep(cells, tmp_path / "ray", workers=2, ray=True, commit=commit)
    assert not pool.failed and not ray.failed and len(pool.done) == len(ray.done) == 12
    pool_rows, ray_rows = _rows(pool.results), _rows(ray.results)
    assert len(pool_rows) == 12 * 2  # one object x two eval backends per cell
    assert pool_rows == ray_rows
