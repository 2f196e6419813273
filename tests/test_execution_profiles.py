"""Physics profiles on the robot executor (flexbench.execution.profile): randomized trials draw the force-space
evaluation's physics for the same seed and reach every backend's object; native robot scenes build and step on
every backend with the arm as in full mode; the CLI and the sweep take every profile with a robot."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.envs.force_space import EnvConfig, ForceSpaceEnv
from flexbench.evaluation.results import read_results
from flexbench.execution import ExecConfig
from flexbench.execution import evaluate as robot_evaluate
from flexbench.execution.executor import Execution, build_robot_scene, refused
from flexbench.execution.profile import ActuatedPolicy, TrialPhysics
from flexbench.learn.policy import AnalyticPolicy
from flexbench.profiles import PARAMETERS

from _bundled import bundled

BACKENDS = ["mujoco", "pybullet", "sapien"]


@pytest.fixture(scope="module")
def cabinet():
    return bundled("cabinet_s2_000")


def test_robot_trials_draw_the_physics_of_the_force_space_evaluations_episodes():
    """Object 1 of 2 drawers, 3 trials, seed 7: its trials draw what the force-space evaluation's slots 3..5 draw
    (eval's layout: one slot per object and trial), every parameter; another seed draws other physics."""
    drawers = [bundled("cabinet_s2_000"), bundled("cabinet_s2_001")]
    trials, seed = 3, 7
    env = ForceSpaceEnv(drawers, EnvConfig(joint="prismatic", num_envs=2 * trials, profile="randomized"), "mujoco",
                        slot_objects=[[k] for k in range(2) for _ in range(trials)])
    try:
        env.reset(seed=seed)
        episodes = {k: v[trials:] for k, v in env.physics.last_draws.items()}
    finally:
        env.close()
    robot = TrialPhysics("randomized", "prismatic", trials, env.config.max_force, seed, layout=(1, 2))
    assert set(robot.draws) == set(PARAMETERS)
    for name in PARAMETERS:
        assert np.array_equal(robot.draws[name], episodes[name]), name
    other = TrialPhysics("randomized", "prismatic", trials, env.config.max_force, seed + 1, layout=(1, 2))
    assert not np.array_equal(other.draws["moving_mass"], robot.draws["moving_mass"])
    assert TrialPhysics("matched", "prismatic", trials, 5.0, seed).draws == {}


def test_evaluate_with_robot_places_each_object_as_the_force_space_scene_does(monkeypatch, cabinet):
    """Layout = (rank among the handled objects of the object's joint type, how many): the force-space evaluation
    builds one scene per joint type."""
    door = bundled("microwave_s2_000")
    seen = []

    def execute(policy, obj, config, index, recorder, layout):
        seen.append((index, layout))
        return refused(config.trials, config, "timeout", np.zeros(config.trials))

    monkeypatch.setattr(robot_evaluate, "execute_object", execute)
    robot_evaluate.evaluate_with_robot(AnalyticPolicy(), [cabinet, door, cabinet], ExecConfig(trials=1))
    assert seen == [(0, (0, 2)), (1, (0, 1)), (2, (1, 2))]
    seen.clear()
    robot_evaluate.evaluate_with_robot(AnalyticPolicy("revolute"), [cabinet, door, cabinet], ExecConfig(trials=1))
    assert seen == [(1, (0, 1))]


@pytest.mark.parametrize("object_id", ["cabinet_s2_000", "microwave_s2_000"])
def test_the_same_seed_gives_every_backends_robot_scene_the_same_drawn_physics(object_id):
    """Read back from each simulator after the draws were applied: damping and joint friction are the draws, and
    the target joint's effective inertia (the drawn moving mass, inertia scaled with it) agrees across backends."""
    obj = bundled(object_id)
    reports = {}
    for backend in BACKENDS:
        physics = TrialPhysics("randomized", obj.joint_type, 2, 5.0, seed=4)
        sim = build_robot_scene(obj, ExecConfig(backend=backend, trials=2, profile="randomized"), np.zeros(2))
        try:
            physics.apply(sim)
            reports[backend] = np.array([[r.effective_inertia, r.damping, r.joint_friction] for r in sim.physics_report()])
        finally:
            sim.close()
        assert np.allclose(reports[backend][:, 1], physics.draws["damping"], rtol=1e-6), backend
        assert np.allclose(reports[backend][:, 2], physics.draws["joint_friction"], rtol=1e-6), backend
        if obj.joint_type == "prismatic":
            assert np.allclose(reports[backend][:, 0], physics.draws["moving_mass"], rtol=1e-3), backend
    for backend in BACKENDS[1:]:
        assert np.allclose(reports[backend], reports["mujoco"], rtol=1e-3), (backend, reports)


def test_actuated_forces_are_late_by_one_step_where_drawn_noisy_and_within_the_force_limit():
    states = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], (8, 1))
    push = np.tile([5.0, 0.0, 0.0], (8, 1))  # the analytic drawer policy's force for these states
    quiet = TrialPhysics("randomized", "prismatic", 8, 5.0, seed=2)
    late = quiet.draws["latency_steps"] > 0
    assert late.any() and not late.all()  # seed 2 draws both kinds among 8 trials
    quiet.physics.noise_std[:] = 0.0  # latency alone
    policy = ActuatedPolicy(AnalyticPolicy("prismatic"), quiet)
    first, second = policy.act(states), policy.act(states)
    assert np.allclose(first[late], 0.0) and np.allclose(first[~late], push[~late]) and np.allclose(second, push)
    noisy = ActuatedPolicy(AnalyticPolicy("prismatic"), TrialPhysics("randomized", "prismatic", 8, 5.0, seed=2))
    forces = np.r_[noisy.act(states), noisy.act(states)]
    assert not np.allclose(forces[8:], push) and (np.linalg.norm(forces, axis=1) <= 5.0 + 1e-9).all()
    assert TrialPhysics("matched", "prismatic", 8, 5.0, seed=2).policy(policy.inner) is policy.inner


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_native_robot_scene_builds_and_steps_with_the_arm_as_in_full_mode(backend, cabinet):
    """The object native, the arm the same: at one joint configuration both scenes put the TCP at the same pose,
    and five control steps towards a target 3 cm higher (the arm touching nothing) move the arm the same way."""
    poses, arms = {}, {}
    for profile in ("matched", "native"):
        config = ExecConfig(backend=backend, trials=2, profile=profile)
        sim = build_robot_scene(cabinet, config, np.zeros(2))
        try:
            assert sim.spec.mode == ("native" if profile == "native" else "full") and sim.robots is not None
            desc = sim.robots.description
            sim.robots.set_joint_state(np.arange(2), np.tile(desc.home, (2, 1)))
            poses[profile] = sim.robots.ee_poses().copy()
            run = Execution(sim, AnalyticPolicy(), config)
            run.osc.set_targets(poses[profile][:, :3] + [0.0, 0.0, 0.03], poses[profile][:, 3:])
            for _ in range(5):
                run.step()
            assert np.isfinite(sim.robots.ee_poses()).all() and np.isfinite(sim.joint_positions()).all()
            assert run.active.all(), run.failure
            arms[profile] = sim.robots.arm_positions().copy()
            assert np.abs(arms[profile] - desc.home).max() > 1e-3  # it moved
        finally:
            sim.close()
    assert np.allclose(poses["native"], poses["matched"], atol=1e-6)
    assert np.allclose(arms["native"], arms["matched"], atol=1e-6), arms["native"] - arms["matched"]


def test_exec_config_names_a_bad_profile():
    with pytest.raises(ValueError, match="profile: profile 'windy'"):
        ExecConfig(profile="windy").check()


def test_cli_robot_eval_under_the_randomized_profile_writes_its_rows(tmp_path):
    result = CliRunner().invoke(app, ["eval", "--policy", "analytic:prismatic", "--robot", "panda", "--split", "train",
                                      "--profile", "randomized", "--trials", "1", "--seeds", "1", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    (row,) = read_results(tmp_path / "results_raw.csv")
    assert (row.robot, row.profile, row.profile_version, row.n_episodes) == ("panda", "randomized", 1, 1)
