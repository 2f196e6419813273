"""Aggregation of raw results into leaderboards: known inputs give known means, stds and intervals."""

import csv
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.leaderboard import (LeaderboardError, aggregate, build, matrix_markdown, matrix_over_categories, read_raw,
                                   t_quantile_975)

COLUMNS = ["run_id", "method", "train_backend", "eval_backend", "robot", "object_id", "object_category", "split",
           "seed", "n_episodes", "success_rate", "train_env_steps", "wall_time_s", "hardware", "flexbench_version",
           "date_utc"]


def write_raw(path: Path, rows: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})
    return path


def row(seed, obj, success, n=20, cat="cabinet", method="flex", train="mujoco", ev="sapien", steps=1000):
    return dict(run_id=f"{method}-{train}-{seed}", method=method, train_backend=train, eval_backend=ev, robot="none",
                object_id=obj, object_category=cat, split="test", seed=seed, n_episodes=n, success_rate=success,
                train_env_steps=steps * (seed + 1), wall_time_s=10.0, hardware="cpu", flexbench_version="0.1.0",
                date_utc=f"2026-12-1{seed}")


def test_known_mean_std_and_interval(tmp_path):
    # Three seeds; per seed the category success is the episode-weighted mean over its objects.
    rows = [row(0, "a", 1.0), row(0, "b", 0.5), row(1, "a", 0.5), row(1, "b", 0.5), row(2, "a", 0.0, n=10),
            row(2, "b", 0.3, n=30)]
    lb = aggregate(read_raw([write_raw(tmp_path / "r" / "results_raw.csv", rows)]))
    assert len(lb) == 1
    r = lb[0]
    per_seed = [0.75, 0.5, 0.225]
    mean = sum(per_seed) / 3
    std = math.sqrt(sum((s - mean) ** 2 for s in per_seed) / 2)
    half = 4.302652729911275 * std / math.sqrt(3)  # t_{0.975, 2}
    assert r.n_seeds == 3 and r.n_episodes_total == 120
    assert r.success_mean == pytest.approx(mean)
    assert r.success_std == pytest.approx(std)
    assert r.success_ci95_lo == pytest.approx(max(0.0, mean - half))
    assert r.success_ci95_hi == pytest.approx(min(1.0, mean + half))
    assert r.train_env_steps == pytest.approx(2000.0)  # mean over the three runs
    assert r.date_utc == "2026-12-12"


def test_groups_are_separate_and_single_seed_has_no_interval(tmp_path):
    rows = [row(0, "a", 1.0, ev="sapien"), row(0, "a", 0.2, ev="pybullet"), row(0, "m", 0.4, cat="microwave")]
    lb = aggregate(read_raw([write_raw(tmp_path / "results_raw.csv", rows)]))
    assert [(r.eval_backend, r.object_category) for r in lb] == [("pybullet", "cabinet"), ("sapien", "cabinet"),
                                                                ("sapien", "microwave")]
    assert all(r.n_seeds == 1 and math.isnan(r.success_std) and math.isnan(r.success_ci95_lo) for r in lb)
    assert t_quantile_975(1) == pytest.approx(12.706204736)


def test_build_is_byte_for_byte_deterministic(tmp_path):
    rows = [row(s, o, (s + 1) * 0.2, ev=e, train=t) for s in range(3) for o in "ab" for e in ("mujoco", "sapien")
            for t in ("mujoco", "pybullet")]
    src = write_raw(tmp_path / "raw" / "results_raw.csv", rows)
    build([src], tmp_path / "one")
    build([src.parent], tmp_path / "two")
    for name in ("leaderboard.csv", "leaderboard.md", "leaderboard.png", "transfer_matrix.md", "transfer_matrix.png"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_bad_input_names_file_and_field(tmp_path):
    bad = write_raw(tmp_path / "results_raw.csv", [row(0, "a", 1.0)])
    bad.write_text(bad.read_text().replace(",1.0,", ",lots,"))
    with pytest.raises(LeaderboardError, match=r"results_raw.csv:2: field 'success_rate'"):
        read_raw([bad])
    (tmp_path / "x.csv").write_text("method,seed\nflex,0\n")
    with pytest.raises(LeaderboardError, match="missing column"):
        read_raw([tmp_path / "x.csv"])
    res = CliRunner().invoke(app, ["leaderboard", "--results", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no such file" in res.output


def test_matrix_averages_categories_and_leaves_out_untrained_baselines(tmp_path):
    rows = [row(0, "a", 1.0, cat="cabinet", ev="sapien"), row(0, "m", 0.5, cat="microwave", ev="sapien"),
            row(0, "a", 0.2, cat="cabinet", ev="mujoco", train="pybullet"),
            row(0, "a", 1.0, method="analytic", train="none", ev="sapien")]
    lb = aggregate(read_raw([write_raw(tmp_path / "results_raw.csv", rows)]))
    train, evals, matrix = matrix_over_categories(lb)
    assert train == ["flex: mujoco", "flex: pybullet"] and evals == ["mujoco", "sapien"]
    assert math.isnan(matrix[0][0]) and matrix[0][1] == pytest.approx(0.75)
    assert matrix[1][0] == pytest.approx(0.2) and math.isnan(matrix[1][1])
    md = matrix_markdown(train, evals, matrix)
    assert "| flex: mujoco |  | 0.750 |" in md and "| flex: pybullet | 0.200 |  |" in md


def test_a_seed_of_a_trained_method_is_its_training_run(tmp_path):
    # Two training runs, each evaluated with two evaluation seeds: two independent seeds, not two eval seeds.
    rows = []
    for run, successes in (("run-a", (1.0, 0.8)), ("run-b", (0.2, 0.4))):
        for eval_seed, success in enumerate(successes):
            rows.append({**row(eval_seed, "o", success), "run_id": run})
    rows += [row(s, "o", 1.0, method="analytic", train="none") | {"run_id": "analytic"} for s in range(4)]
    lb = {r.method: r for r in aggregate(read_raw([write_raw(tmp_path / "results_raw.csv", rows)]))}
    assert lb["flex"].n_seeds == 2 and lb["flex"].success_mean == pytest.approx(0.6)
    assert lb["flex"].success_std == pytest.approx(math.sqrt(2 * 0.3**2))
    assert lb["analytic"].n_seeds == 4 and lb["analytic"].n_episodes_total == 80
