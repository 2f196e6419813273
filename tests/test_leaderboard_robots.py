"""Robot leaderboards from generated result rows: Table II per backend with the paper's column and every baseline,
the robot transfer cube with intervals, episode counts and paired differences, the failure breakdown, byte-for-byte
regeneration through `flexbench leaderboard`, and the committed robot sweep files."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from _result_rows import result_row
from flexbench.cli.main import app
from flexbench.evaluation.results import write_results
from flexbench.leaderboard import (IN_REACH_NOTE, PAPER_TABLE_II, TABLE_II_BASELINES, _in_reach_cell, aggregate, build,
                                   failure_breakdown, robot_transfer_cube, table2_markdown)
from flexbench.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("mujoco", "sapien")


def robot_row(robot="panda", train="mujoco", ev="mujoco", run=0, success=0.5, n=10, cat="cabinet", method="flex",
              fails=None, **extra):
    """A robot row: trained rows carry run `run` of `train`; baselines (train 'none') an evaluation seed."""
    trained = train != "none"
    failures = fails if fails is not None else {"fail_timeout": n - round(success * n)}
    return result_row(run_id=f"{method}-{train}-{robot}-{run}" if trained else f"{method}-{robot}", method=method,
                      train_backend=train, train_profile="matched" if trained else "none", eval_backend=ev,
                      robot=robot, grasp_mode="grasp", object_category=cat, object_id=f"{cat}_0",
                      joint_type="revolute" if cat in ("microwave", "dishwasher") else "prismatic",
                      seed=0 if trained else run, n_episodes=n, success_rate=success,
                      **{"fail_timeout": 0, "fail_no_reachable_grasp": 0, "fail_grasp_lost": 0, "fail_wrong_joint_type": 0,
                         "fail_sim_error": 0}
                      | failures, **extra)


def grid() -> list:
    """Two robots, two backends, two categories; trained runs 0-1 on each backend, and the three baselines."""
    rows = []
    for robot in ("panda", "ur5e"):
        for cat in ("cabinet", "microwave"):
            for ev in BACKENDS:
                for train in BACKENDS:
                    rows += [robot_row(robot, train, ev, run, 0.2 + 0.3 * run + 0.1 * (train == ev), cat=cat)
                             for run in (0, 1)]
                rows += [robot_row(robot, "none", ev, seed, 0.1 * seed, cat=cat, method=m)
                         for m in TABLE_II_BASELINES for seed in (0, 1)]
    return rows


def test_table2_has_the_paper_column_every_baseline_and_intervals_with_episodes():
    md = table2_markdown(aggregate(grid()))
    assert md.startswith("Each cell: success over all its episodes")
    sections = md.split("### ")[1:]
    assert [s.splitlines()[0] for s in sections] == [
        f"Table II: {b}, profile matched, grasp mode grasp" for b in BACKENDS]
    header = sections[0].splitlines()[2]
    assert "paper: FLEX (Fang et al., FLEX, Table II)" in header
    assert header.endswith("| flex (matched-trained), trained on mujoco | random | constant | analytic |")
    lines = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in sections[0].splitlines()[4:] if line}
    assert list(lines) == [("panda", "cabinet"), ("panda", "microwave"), ("ur5e", "cabinet"), ("ur5e", "microwave")]
    cells = [c.strip() for c in lines[("ur5e", "microwave")].split("|")[3:-1]]
    assert cells[0] == f"{PAPER_TABLE_II[('ur5e', 'microwave')]:.2f}" == "0.53"
    # the trained policy executed where it was trained: runs at 3/10 and 6/10, so 9 of 20 episodes, whose Wilson
    # score interval is [0.258, 0.658] (a textbook value: Newcombe 1998's method 3)
    assert cells[1] == "0.45 [0.26, 0.66] (n 20)"
    # a baseline with one evaluation seed still has an interval: 1 success in 10 episodes, Wilson [0.018, 0.404]
    one_seed = [r for r in grid() if r.train_backend != "none" or r.seed == 1]
    single = table2_markdown(aggregate(one_seed)).split("### ")[1].splitlines()
    assert single[4].split("|")[5].strip() == "0.10 [0.02, 0.40] (n 10)"
    assert all(c.endswith("(n 20)") for c in cells[2:]) and len(cells) == 5


def test_table2_leaves_a_missing_baseline_empty_not_absent():
    rows = [r for r in grid() if r.method != "constant"]
    section = table2_markdown(aggregate(rows)).split("### ")[1].splitlines()
    assert section[2].endswith("| random | constant | analytic |")
    assert all(line.split("|")[-3].strip() == "" for line in section[4:] if line)


def test_success_in_reach_leaves_out_the_trials_with_no_reachable_grasp():
    rows = [robot_row(success=0.6, n=10, fails={"fail_no_reachable_grasp": 4}),  # 6 of the 6 in reach opened
            robot_row(run=1, success=0.0, n=10, fails={"fail_no_reachable_grasp": 10})]
    first, second = (table2_markdown(aggregate([r]), "Success in reach", IN_REACH_NOTE, _in_reach_cell)
                     .split("### ")[1].splitlines()[4].split("|")[4].strip() for r in rows)
    assert first == "1.00 [0.61, 1.00] (n 6 of 10)"  # Wilson: 6 of 6
    assert second == "- (n 0 of 10)"  # none in reach: no rate, not a zero
    both = aggregate(rows)
    assert table2_markdown(both).split("### ")[1].splitlines()[4].split("|")[4].strip() == "0.30 [0.15, 0.52] (n 20)"
    assert _in_reach_cell([r for r in both if r.method == "flex"][0]) == "1.00 [0.61, 1.00] (n 6 of 20)"
    # a v2 row did not record reach (it counted those trials as grasp_lost): no rate, whatever its counts say
    (old,) = aggregate([robot_row(success=0.6, n=10, schema_version=2)])
    assert _in_reach_cell(old) == "- (reach not recorded: schema v2 rows)"


def test_cube_cells_have_intervals_episode_counts_and_paired_differences():
    cube = robot_transfer_cube(grid() + [result_row()])  # a force-space row stays out of the cube
    assert list(cube) == [("panda", "grasp"), ("ur5e", "grasp")]
    (m,) = cube[("panda", "grasp")]
    assert m.cols == list(BACKENDS) and m.rows == ["flex (matched-trained), prismatic: mujoco",
                                                   "flex (matched-trained), prismatic: sapien",
                                                   "flex (matched-trained), revolute: mujoco",
                                                   "flex (matched-trained), revolute: sapien"]
    home, away = m.cells[0]
    assert home.diff is None and home.n_episodes == 20 and home.success.mean == pytest.approx(0.45)
    assert away.success.mean == pytest.approx(0.35)
    assert away.diff.mean == pytest.approx(-0.1) and away.diff.lo == pytest.approx(-0.1)  # the same drop in both runs
    assert away.success.lo >= 0.0 and away.success.hi <= 1.0


def test_failure_breakdown_counts_every_episode_by_reason():
    rows = [robot_row(success=0.5, n=10, fails={"fail_grasp_lost": 3, "fail_timeout": 2}),
            robot_row(run=1, success=0.0, n=10, fails={"fail_sim_error": 10}),
            robot_row(ev="sapien", success=1.0, n=10)]
    (mujoco, sapien) = failure_breakdown(rows)
    assert (mujoco.eval_backend, mujoco.n_episodes, mujoco.n_success) == ("mujoco", 20, 5)
    assert (mujoco.fail_grasp_lost, mujoco.fail_timeout, mujoco.fail_sim_error) == (3, 2, 10)
    assert (sapien.n_success, sapien.fail_timeout) == (10, 0)


def test_leaderboard_command_regenerates_the_robot_tables_byte_for_byte(tmp_path):
    raw = tmp_path / "raw"
    write_results(raw / "force" / "results_raw.csv", [result_row(), result_row(run_id="flex-mujoco-1", seed=1)])
    write_results(raw / "robots" / "results_raw.csv", grid())
    outputs = []
    for name in ("one", "two"):
        res = CliRunner().invoke(app, ["leaderboard", "--results", str(raw), "--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
        outputs.append(sorted(p.name for p in (tmp_path / name).iterdir()))
    assert outputs[0] == outputs[1] == sorted(
        ["leaderboard.csv", "leaderboard.md", "leaderboard.png", "transfer_matrix.md", "transfer_matrix.png",
         "robot_table2.md", "robot_in_reach.md", "robot_transfer_cube.md", "robot_transfer_cube_panda_grasp.png",
         "robot_transfer_cube_ur5e_grasp.png", "robot_failures.csv", "robot_failures.md", "robot_failures.png"])
    for name in outputs[0]:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name
    # the force-space transfer matrix holds the force-space policy only; robot rows go to the cube
    assert "robot" not in (tmp_path / "one" / "transfer_matrix.md").read_text()
    cube = (tmp_path / "one" / "robot_transfer_cube.md").read_text()
    assert "### robot: panda, grasp mode grasp" in cube and "(n 20) (Δ -0.100" in cube


def test_force_space_outputs_are_unchanged_without_robot_rows(tmp_path):
    write_results(tmp_path / "raw" / "results_raw.csv", [result_row(), result_row(run_id="flex-mujoco-1", seed=1)])
    build([tmp_path / "raw"], tmp_path / "out")
    assert not list((tmp_path / "out").glob("robot_*"))
    assert "(n " not in (tmp_path / "out" / "transfer_matrix.md").read_text()


@pytest.mark.parametrize("name", ["robots_sweep.yaml", "robots_tiny.yaml"])
def test_committed_robot_sweeps_load(name):
    cells, out = load_sweep(ROOT / "leaderboards" / name)
    assert out is not None and all(c.robot != "none" for c in cells)
    if name == "robots_sweep.yaml":
        assert {c.profile for c in cells} == {"matched", "randomized", "native"}
        assert {c.robot for c in cells} == {"panda", "ur5e", "kinova3"}
        assert {c.method for c in cells} == {"td3", *TABLE_II_BASELINES}
        assert {b for c in cells for b in c.eval_backends} == {c.train_backend for c in cells if c.trained} == {
            "mujoco", "sapien", "pybullet"}
