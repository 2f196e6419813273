"""Physics profiles, baselines and the v2 metrics: the committed ranges, determinism across backends and re-runs,
exact built-in names, outside policies, what the metrics measure, and the results schema's versions."""

import math
import sys
import types

import numpy as np
import pytest
from typer.testing import CliRunner

from _force_space_fakes import fake_backend, make_drawer
from flexbench.baselines import ConstantPolicy, RandomPolicy, resolve_policy
from flexbench.cli.main import app
from flexbench.envs.force_space import EnvConfig, EnvConfigError, ForceSpaceEnv
from flexbench.evaluation.eval import EvalConfig, evaluate_policy, result_rows
from flexbench.evaluation.results import COLUMNS, COLUMNS_V1, COLUMNS_V2, ResultsError, format_value, read_results, write_results
from flexbench.learn.policy import AnalyticPolicy, PolicyError
from flexbench.objects.splits import load_split_objects
from flexbench.runs import read_card
from flexbench.profiles import PARAMETERS, ProfileError, load_profile, native_report, profiles_dir, read_profile_file

BACKENDS = ("mujoco", "sapien", "pybullet")


def test_randomized_profile_file_has_every_parameter_with_its_source():
    p = load_profile("randomized")
    assert (p.name, p.version, p.id) == ("randomized", 1, "randomized_v1")
    assert load_profile("randomized_v1") == p
    for name in PARAMETERS:
        for joint in ("prismatic", "revolute"):
            r = p.range(name, joint)
            assert 0 <= r.low <= r.high
    assert p.range("damping", "prismatic").high > p.range("damping", "revolute").high  # N s/m vs N m s/rad
    assert load_profile("matched").randomized is False and load_profile("native_v1").id == "native_v1"


def test_bad_profiles_fail_with_one_line(tmp_path):
    with pytest.raises(ProfileError, match="expected one of matched, randomized, native"):
        load_profile("wobbly")
    with pytest.raises(ProfileError, match="no file .*randomized_v9.yaml"):
        load_profile("randomized_v9")
    with pytest.raises(EnvConfigError, match="profile: "):
        EnvConfig(profile="wobbly").check()
    text = (profiles_dir() / "randomized_v1.yaml").read_text()
    bad = tmp_path / "randomized_v1.yaml"
    bad.write_text(text.replace("low: 1.0\n    high: 5.0", "low: 6.0\n    high: 5.0"))
    with pytest.raises(ProfileError, match=r"randomized_v1.yaml: field 'parameters.moving_mass': expected 0 <= low"):
        read_profile_file(bad)
    bad.write_text(text.replace("version: 1", "version: 2"))
    with pytest.raises(ProfileError, match="match the file name"):
        read_profile_file(bad)


@pytest.mark.parametrize("joint", ["prismatic", "revolute"])
def test_randomized_draws_are_identical_on_every_backend_and_change_the_physics(joint):
    objects = bundled(joint, 2)
    cfg = EnvConfig(joint=joint, num_envs=6, frame="world", profile="randomized", episode_steps=60)
    draws, steps = {}, {}
    for name in BACKENDS:
        env = ForceSpaceEnv(objects, cfg, name)
        env.reset(seed=3)
        draws[name] = {k: v.copy() for k, v in env.physics.last_draws.items()}
        draws[name]["state"] = env.world_state.copy()
        policy = AnalyticPolicy(joint)
        while env.running.any():
            env.step(policy.act(env.world_state))
        steps[name] = env.log.length.mean()
        env.close()
    for name in BACKENDS[1:]:
        for k, v in draws["mujoco"].items():
            np.testing.assert_allclose(draws[name][k], v, atol=1e-6, err_msg=f"{name}: {k}")
    # the same seed and slots under matched physics open faster than under the heavier, frictional draws
    env = ForceSpaceEnv(objects, EnvConfig(joint=joint, num_envs=6, frame="world", episode_steps=60), "mujoco")
    env.reset(seed=3)
    while env.running.any():
        env.step(AnalyticPolicy(joint).act(env.world_state))
    assert env.log.length.mean() < steps["mujoco"]
    env.close()


def bundled(joint: str, n: int = 1):
    return [o for o in load_split_objects("default", "test") if o.joint_type == joint][:n]


def test_randomized_evaluation_repeats_row_for_row_and_differs_from_matched():
    objects = bundled("prismatic") + bundled("revolute")
    backend = "mujoco"

    def rows(profile, policy):
        run = evaluate_policy(policy, objects, EvalConfig(backend=backend, trials=3, seeds=2, profile=profile,
                                                          episode_steps=40))
        return [{k: format_value(v) for k, v in r.__dict__.items() if k != "date_utc"}  # NaN as written: empty
                for r in result_rows(run, None, "random", backend, "test", "hw", "0", "abc")]

    first, again = rows("randomized", RandomPolicy()), rows("randomized", RandomPolicy())
    assert first == again
    assert all(r["profile"] == "randomized" and r["profile_version"] == "1" for r in first)
    matched = rows("matched", RandomPolicy())
    assert [r["work_mean"] for r in matched] != [r["work_mean"] for r in first]


def test_latency_and_noise_reach_the_applied_force():
    env = ForceSpaceEnv(bundled("prismatic"), EnvConfig(num_envs=64, frame="world", profile="randomized"), "mujoco")
    env.reset(seed=0)
    command = np.tile([5.0, 0.0, 0.0], (64, 1))
    env.step(command)
    latent = env.physics.latent
    assert 0 < latent.sum() < 64
    assert np.all(np.abs(env.force[latent, 0]) < 2.5) and np.all(env.force[~latent, 0] > 2.5)  # late: only noise
    assert np.all(np.linalg.norm(env.force, axis=1) <= 5.0 + 1e-9)
    env.step(command)
    assert not np.allclose(env.force, command)  # noise
    np.testing.assert_allclose(env.force[:, 0], 5.0, atol=2.0)


def test_builtin_names_are_exact_and_outside_policies_load(tmp_path, monkeypatch):
    assert resolve_policy("random").method == "random" and resolve_policy("constant").method == "constant"
    assert resolve_policy("analytic:revolute").policy.joint == "revolute"
    folder = tmp_path / "analytic_policy"
    folder.mkdir()
    with pytest.raises(PolicyError, match="analytic_policy"):  # a folder of that name is a run folder, not a built-in
        resolve_policy(str(folder))
    (tmp_path / "random").mkdir()
    monkeypatch.chdir(tmp_path)
    assert resolve_policy("random").method == "random"  # the exact name is the built-in, even beside a folder
    with pytest.raises(PolicyError, match="random"):  # ./random is the folder (not a run folder here)
        resolve_policy("./random")
    module = types.ModuleType("outside_policies")
    module.push_x = lambda states: np.tile([9.0, 0.0, 0.0], (len(states), 1))
    module.broken = lambda states: np.zeros((len(states), 2))
    monkeypatch.setitem(sys.modules, "outside_policies", module)
    outside = resolve_policy("outside_policies:push_x")
    assert outside.method == "outside_policies:push_x"
    np.testing.assert_allclose(outside.policy.act(np.zeros((2, 6))), [[5.0, 0, 0]] * 2)  # clipped to the limit
    with pytest.raises(PolicyError, match=r"expected finite forces of shape \(2, 3\)"):
        resolve_policy("outside_policies:broken").policy.act(np.zeros((2, 6)))
    with pytest.raises(PolicyError, match="cannot import"):
        resolve_policy("no_such_module_here:fn")


def test_random_and_constant_baselines():
    p = RandomPolicy()
    p.reseed(4)
    a = p.act(np.zeros((100, 6)))
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 5.0)
    assert abs(a.mean(axis=0)).max() < 1.5
    p.reseed(4)
    np.testing.assert_array_equal(p.act(np.zeros((100, 6))), a)
    np.testing.assert_array_equal(ConstantPolicy().act(np.ones((2, 6))), [[5.0, 0, 0]] * 2)


def test_metrics_measure_what_they_claim():
    drawer = make_drawer()
    run = evaluate_policy(AnalyticPolicy("prismatic"), [drawer], EvalConfig(backend=fake_backend(), trials=4, seeds=1))
    m = run.results[0].metrics
    assert m.success.all() and np.all(m.length < 200)
    np.testing.assert_allclose(m.peak_force, 5.0)
    np.testing.assert_allclose(m.mean_force, 5.0)
    np.testing.assert_allclose(m.chi, 1.0, atol=1e-6)
    lo, hi = drawer.joint_range
    # the analytic force is along the axis: work = force x the distance the joint moved
    np.testing.assert_allclose(m.work, 5.0 * m.open_fraction * (hi - lo), rtol=1e-6)
    assert np.all(m.open_fraction >= 0.8)
    row = result_rows(run, None, "analytic", "fake", "test", "hw", "0", "abc")[0]
    assert row.steps_to_open_success_mean == row.steps_to_open_censored_mean == m.length.mean()
    blocked = evaluate_policy(ConstantPolicy(direction=(0.0, 0.0, 1.0)), [drawer],
                              EvalConfig(backend=fake_backend(), trials=2, seeds=1, episode_steps=15))
    row = result_rows(blocked, None, "constant", "fake", "test", "hw", "0", "abc")[0]
    assert (row.n_success, row.fail_timeout, row.steps_to_open_censored_mean) == (0, 2, 15.0)
    assert math.isnan(row.steps_to_open_success_mean)


def test_results_schema_v3_v2_v1_upgrades_and_unknown_versions(tmp_path):
    run = evaluate_policy(ConstantPolicy(direction=(0.0, 0.0, 1.0)), [make_drawer()],
                          EvalConfig(backend=fake_backend(), trials=2, seeds=1, episode_steps=5))
    path = write_results(tmp_path / "results_raw.csv", result_rows(run, None, "constant", "fake", "t", "hw", "0", "c"))
    header, line = path.read_text().splitlines()
    assert tuple(header.split(",")) == COLUMNS
    assert line.split(",")[COLUMNS.index("steps_to_open_success_mean")] == ""  # does not apply: empty
    assert read_results(path)[0].schema_version == 3
    v1 = tmp_path / "v1.csv"
    v1.write_text(",".join(COLUMNS_V1) + "\n1,r,d,flex,td3,mujoco,sapien,none,7310,microwave,revolute,test,0,10,0.7,"
                  "1.0,50.0,100,10.0,24,hw,0.1.0,abc,sapien 3,h\n")
    old = read_results(v1)[0]
    assert (old.schema_version, old.profile, old.n_success, old.fail_timeout) == (1, "matched", 7, 3)
    assert math.isnan(old.chi_mean)
    # v2 had no no_reachable_grasp column (it counted those trials as grasp_lost): read as 0, the version kept
    values = dict(zip(COLUMNS, line.split(",")))
    v2 = tmp_path / "v2.csv"
    v2.write_text(",".join(COLUMNS_V2) + "\n" + ",".join({**values, "schema_version": "2", "run_id": "v2-run",
                                                            "fail_grasp_lost": "2", "fail_timeout": "0"}[c] for c in COLUMNS_V2) + "\n")
    upgraded = read_results(v2)[0]
    assert (upgraded.schema_version, upgraded.fail_no_reachable_grasp, upgraded.fail_grasp_lost) == (2, 0, 2)
    # merged into a v3 file, the old rows keep their versions and read back as they were
    merged = write_results(path, [old, upgraded])
    assert {r.schema_version for r in read_results(merged)} == {1, 2, 3}
    v4 = tmp_path / "v4.csv"
    v4.write_text(header.replace("chi_mean", "chi_median") + "\n" + line.replace("3,", "4,", 1) + "\n")
    with pytest.raises(ResultsError, match=r"v4.csv:1: results schema v4 is not readable by this flexbench"):
        read_results(v4)
    newer = tmp_path / "newer_row.csv"
    newer.write_text(header + "\n" + line.replace("3,", "4,", 1) + "\n")
    with pytest.raises(ResultsError, match=r"newer_row.csv:2: field 'schema_version': 4 under a v3 header"):
        read_results(newer)


def test_eval_cli_profile_and_baseline(tmp_path):
    res = CliRunner().invoke(app, ["eval", "--policy", "constant", "--backend", "mujoco", "--profile", "randomized",
                                   "--trials", "1", "--seeds", "1", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    rows = read_results(tmp_path / "results_raw.csv")
    assert {r.method for r in rows} == {"constant"} and {r.profile for r in rows} == {"randomized"}
    assert len(rows) == 13
    res = CliRunner().invoke(app, ["eval", "--policy", "constant", "--profile", "wobbly", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--profile" in res.output


def test_native_report_reads_back_what_each_simulator_made_of_an_object(tmp_path):
    out = tmp_path / "native.md"
    res = CliRunner().invoke(app, ["profiles", "native-report", "--backends", ",".join(BACKENDS), "--out", str(out)])
    assert res.exit_code == 0, res.output
    rows = []
    for name in BACKENDS:
        rows += native_report(name, bundled("prismatic"))
    assert [r.backend for r in rows] == list(BACKENDS)
    for r in rows:  # matched: the PhysicsSpec's moving mass and damping on every backend, whatever native holds
        assert r.matched.effective_inertia == pytest.approx(1.0, rel=1e-3)
        assert r.matched.damping == pytest.approx(5.0)
        assert r.refused or math.isfinite(r.native.effective_inertia)
    text = out.read_text()
    assert all(f"| {b} | {rows[0].object} |" in text for b in BACKENDS)


def test_profiles_show_cli():
    res = CliRunner().invoke(app, ["profiles", "show", "randomized"])
    assert res.exit_code == 0 and "moving_mass" in res.output and "latency_steps" in res.output
    assert CliRunner().invoke(app, ["profiles", "show", "wobbly"]).exit_code == 2


def test_transfer_cli_evaluates_every_profile(tmp_path):
    res = CliRunner().invoke(app, ["transfer", "--policy", "random", "--backends", "mujoco,pybullet",
                                   "--profile", "matched,randomized", "--trials", "1", "--seeds", "1",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    rows = read_results(tmp_path / "results_raw.csv")
    assert {(r.profile, r.eval_backend) for r in rows} == {(p, b) for p in ("matched", "randomized")
                                                           for b in ("mujoco", "pybullet")}
    assert len(rows) == 2 * 2 * 13


def test_train_cli_records_the_profile_in_the_run_card(tmp_path):
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", "--profile", "randomized", "--envs", "4", "--max-steps", "400",
                                   "--out", str(run)])
    assert res.exit_code == 0, res.output
    card = read_card(run)
    assert card["env"]["profile"] == card["config"]["env"]["profile"] == "randomized_v1"
    resolved = resolve_policy(str(run))
    evaluated = evaluate_policy(resolved.policy, [make_drawer()], EvalConfig(backend=fake_backend(), trials=1, seeds=1))
    (row,) = result_rows(evaluated, resolved.card, resolved.method, "fake", "test", "hw", "0", "abc")
    assert (row.train_profile, row.profile, row.method) == ("randomized", "matched", "flex")
    res = CliRunner().invoke(app, ["train", "--profile", "wobbly", "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2 and "--profile" in res.output


def test_randomization_strength_moves_draws_from_matched_to_the_full_ranges():
    from flexbench.learn.train import TrainConfig
    from flexbench.profiles import EpisodePhysics

    def draws(strength):
        physics = EpisodePhysics(load_profile("randomized"), "prismatic", 8, 5.0, seed=1)
        physics.strength = strength
        return physics.draw(500)

    full, half, none = draws(1.0), draws(0.5), draws(0.0)
    np.testing.assert_allclose(none["moving_mass"], 1.0)
    np.testing.assert_allclose(none["damping"], 5.0)
    for name in ("joint_friction", "force_noise", "axis_tilt", "handle_offset", "latency_steps"):
        assert not none[name].any(), name
    np.testing.assert_allclose(half["moving_mass"], 1.0 + 0.5 * (full["moving_mass"] - 1.0))
    assert 0.3 < half["latency_steps"].mean() / full["latency_steps"].mean() < 0.7
    assert TrainConfig(env=EnvConfig(profile="randomized")).resolved().curriculum.strengths == (0.0, 0.5, 1.0)
    revolute = TrainConfig(env=EnvConfig(joint="revolute", profile="randomized")).resolved().curriculum
    assert revolute.strengths[0] == 0.0 and revolute.strengths[-1] == 1.0
    assert len(revolute.strengths) == len(revolute.stages)
    assert TrainConfig(env=EnvConfig(joint="revolute")).resolved().curriculum.strengths == ()
