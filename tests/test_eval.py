"""Force-space evaluation: success per object over seeds, results_raw.csv rows (schema, merge, errors), the CLI."""

import json
import math

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _force_space_fakes import fake_backend, make_door, make_drawer
from flexbench.cli.evaluate import parse_angle
from flexbench.cli.main import app
from flexbench.envs.force_space import EnvConfig
from flexbench.evaluation.eval import EvalConfig, evaluate_policy, result_rows
from flexbench.evaluation.results import COLUMNS, ResultsError, read_results, write_results
from flexbench.leaderboard import read_raw
from flexbench.learn.policy import AnalyticPolicy, load_policy
from flexbench.learn.train import TrainConfig, Trainer

torch.set_num_threads(1)


def rows_of(run, card=None, method="analytic"):
    return result_rows(run, card, method, "fake", "test", "test machine", "0.1.0", "abc123")


def test_analytic_policy_succeeds_everywhere_and_rows_follow_the_schema(tmp_path):
    objects = [make_drawer(), make_door(), make_door("dishwasher", tilt=True)]
    run = evaluate_policy(AnalyticPolicy(), objects, EvalConfig(backend=fake_backend(), trials=4, seeds=3),
                          categories=["cabinet", "microwave", "dishwasher"])
    assert len(run.results) == 9 and all(r.success_rate == 1.0 for r in run.results)
    assert {name for name, *_ in run.table("category")} == {"cabinet", "microwave", "dishwasher"}
    rows = rows_of(run)
    path = write_results(tmp_path / "results_raw.csv", rows)
    back = read_results(path)
    assert back == rows
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS and header[0] == "schema_version" and back[0].schema_version == 3
    r = back[0]
    assert (r.method, r.robot, r.eval_backend, r.n_episodes, r.seed) == ("analytic", "none", "fake", 4, 0)
    assert (r.profile, r.profile_version, r.train_profile, r.grasp_mode, r.n_success) == ("matched", 1, "none", "none", 4)
    assert 1 <= r.ep_len_mean < 200 and r.return_mean > 0
    # re-running the same evaluation replaces its rows instead of duplicating them
    write_results(path, rows)
    assert len(read_results(path)) == 9
    assert len(read_raw([path])) == 9  # the leaderboard reads what eval writes


def test_a_policy_pushing_the_wrong_way_fails_and_seeds_differ():
    class Backwards(AnalyticPolicy):
        def act(self, states):
            return -super().act(states)

    config = EvalConfig(backend=fake_backend(), trials=3, seeds=2, episode_steps=20)
    run = evaluate_policy(Backwards("prismatic"), [make_drawer()], config)
    assert [r.success_rate for r in run.results] == [0.0, 0.0]
    assert all((r.lengths == 20).all() for r in run.results)


def test_results_reader_names_file_line_and_field(tmp_path):
    objects = [make_drawer()]
    run = evaluate_policy(AnalyticPolicy(), objects, EvalConfig(backend=fake_backend(), trials=2, seeds=1))
    path = write_results(tmp_path / "results_raw.csv", rows_of(run))
    lines = path.read_text().splitlines()
    bad = lines[1].split(",")
    bad[COLUMNS.index("success_rate")] = "lots"
    path.write_text("\n".join([lines[0], ",".join(bad)]) + "\n")
    with pytest.raises(ResultsError, match=r"results_raw.csv:2: field 'success_rate': 'lots' is not a valid float"):
        read_results(path)
    path.write_text("method,seed\nflex,0\n")
    with pytest.raises(ResultsError, match="missing column"):
        read_results(path)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "prismatic"
    cfg = TrainConfig(backend="mujoco", max_steps=20000, checkpoint_every_s=0, env=EnvConfig(joint="prismatic"))
    Trainer(cfg, out).run()
    return out


def test_eval_cli_writes_rows_for_every_held_out_object_and_seed(tmp_path, trained_run):
    out = tmp_path / "results"
    result = CliRunner().invoke(app, ["eval", "--policy", str(trained_run), "--backend", "pybullet", "--trials", "5",
                                      "--seeds", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = read_results(out / "results_raw.csv")
    card = json.loads((trained_run / "run_card.json").read_text())
    assert len(rows) == 6 * 2  # the test split's six prismatic objects x two seeds
    assert {r.object_category for r in rows} == {"cabinet", "trashcan"}
    for r in rows:
        assert (r.method, r.algo, r.train_backend, r.eval_backend, r.robot) == ("flex", "td3", "mujoco", "pybullet",
                                                                              "none")
        assert (r.run_id, r.train_env_steps, r.config_hash) == (card["run_id"], card["env_steps"], card["config_hash"])
        assert r.sim_version.startswith("pybullet") and r.n_episodes == 5 and r.split == "test"
        assert r.success_rate >= 0.9  # converged in MuJoCo, evaluated in PyBullet at yaws in (-pi, pi)
    assert "per category" in result.output and "chi" in result.output
    assert {r.train_profile for r in rows} == {"matched"}


def test_eval_cli_analytic_covers_both_joint_types(tmp_path):
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic", "--backend", "mujoco", "--trials", "2",
                                      "--seeds", "1", "--yaw-range", "pi/2", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    rows = read_results(tmp_path / "results_raw.csv")
    assert {r.joint_type for r in rows} == {"prismatic", "revolute"} and len(rows) == 13
    assert all(r.success_rate == 1.0 and r.train_backend == "none" for r in rows)


def test_eval_cli_rejects_a_policy_file_that_does_not_match_its_card(tmp_path, trained_run):
    broken = tmp_path / "broken"
    broken.mkdir()
    card = json.loads((trained_run / "run_card.json").read_text())
    card["network"]["hidden"] = [128, 64]
    (broken / "run_card.json").write_text(json.dumps(card))
    (broken / "policy.pt").write_bytes((trained_run / "policy.pt").read_bytes())
    result = CliRunner().invoke(app, ["eval", "--policy", str(broken), "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "policy.pt: tensor 'trunk.0.weight' has shape (400, 6), the run card expects (128, 6)" in result.output
    with pytest.raises(Exception, match="the run card expects"):
        load_policy(broken)


def test_parse_angle():
    assert parse_angle("pi") == pytest.approx(math.pi)
    assert parse_angle("pi/2") == pytest.approx(math.pi / 2)
    assert parse_angle("0.5pi") == pytest.approx(math.pi / 2)
    assert parse_angle("0.3") == pytest.approx(0.3)
    assert np.isfinite(parse_angle("2*pi"))


def test_recorder_receives_every_evaluation_episode_with_unique_indices():
    class Recorder:
        def __init__(self):
            self.indices, self.ended = [], 0

        def begin_episode(self, instance, meta):
            self.indices.append(meta.index)

        def log_initial(self, *args):
            pass

        def log_step(self, *args):
            pass

        def end_episodes(self, instances, success, chi):
            self.ended += len(instances)

    rec = Recorder()
    objects = [make_drawer(), make_door()]
    evaluate_policy(AnalyticPolicy(), objects, EvalConfig(backend=fake_backend(), trials=3, seeds=2), recorder=rec)
    assert rec.ended == len(rec.indices) == 2 * 3 * 2
    assert sorted(rec.indices) == list(range(12))
