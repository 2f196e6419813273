"""End to end: `flexbench train` on every backend, the trained policy follows the axis at any yaw, PPO, resume."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from flexbench.backends import available_backends
from flexbench.cli.main import app
from flexbench.envs.force_space import EnvConfig, ForceSpaceEnv
from flexbench.learn.policy import AnalyticPolicy, load_policy
from flexbench.learn.train import TrainConfig, Trainer
from flexbench.objects.splits import load_split_objects

BACKENDS = ["mujoco", "sapien", "pybullet"]
YAWS = (-3.1, -2.0, -1.0, 0.0, 1.0, 2.0, 3.1)
torch.set_num_threads(1)


def train_cli(out: Path, *args: str) -> dict:
    result = CliRunner().invoke(app, ["train", "--out", str(out), "--threads", "1", "--checkpoint-every", "0", *args])
    assert result.exit_code == 0, result.output
    return json.loads((out / "run_card.json").read_text())


def cos_to_analytic_at_yaws(policy, joint: str, backend: str, steps: int = 4) -> np.ndarray:
    """cos(policy force, opening direction) on every held-out object of `joint`, 4 points each, at every yaw in
    YAWS, at the start of the episode and after `steps` steps of the policy."""
    objects = [o for o in load_split_objects("default", "test") if o.joint_type == joint]
    slots = [[k] for k in range(len(objects)) for _ in range(4)]
    env = ForceSpaceEnv(objects, EnvConfig(joint=joint, num_envs=len(slots), frame="world"), backend,
                        slot_objects=slots)
    analytic = AnalyticPolicy(joint)
    cos = []
    for yaw in YAWS:
        env.yaw_range = (yaw, yaw)
        env.reset(seed=1)
        for _ in range(steps + 1):
            f, g = policy.act(env.world_state), analytic.act(env.world_state)
            run = env.running
            cos.append(np.sum(f * g, axis=1)[run] / (np.linalg.norm(f, axis=1) * np.linalg.norm(g, axis=1))[run])
            env.step(f)
    env.close()
    return np.concatenate(cos)


def test_every_backend_is_registered():
    assert set(BACKENDS) <= set(available_backends())


@pytest.mark.parametrize("backend", BACKENDS)
def test_prismatic_training_converges_and_follows_the_axis_at_any_yaw(tmp_path, backend):
    card = train_cli(tmp_path / "run", "--backend", backend, "--joint", "prismatic", "--max-steps", "30000")
    assert card["converged"] and card["status"] == "converged"
    assert card["chi_last_100"] >= 0.75  # a random policy's chi is about 0 (tests/test_env.py)
    assert card["sim_version"].startswith(backend)
    for name in ("policy.pt", "checkpoint.pt", "learning_curve.csv", "learning_curve.png"):
        assert (tmp_path / "run" / name).stat().st_size > 0
    cos = cos_to_analytic_at_yaws(load_policy(tmp_path / "run"), "prismatic", backend)
    assert cos.min() > 0.9, cos.min()


def test_revolute_curriculum_runs_to_full_yaw_and_follows_the_door_at_any_yaw(tmp_path):
    card = train_cli(tmp_path / "run", "--backend", "mujoco", "--joint", "revolute", "--max-steps", "80000")
    assert card["converged"] and card["curriculum"]["stage"] == 4 and len(card["curriculum"]["advances"]) == 4
    cos = cos_to_analytic_at_yaws(load_policy(tmp_path / "run"), "revolute", "mujoco")
    assert np.median(cos) > 0.95 and cos.min() > 0.8, (np.median(cos), cos.min())


def test_ppo_through_rsl_rl_trains_a_loadable_policy(tmp_path):
    card = train_cli(tmp_path / "run", "--algo", "ppo", "--joint", "prismatic", "--max-steps", "12000")
    assert card["network"]["kind"] == "mlp-elu" and card["updates"] >= 5
    assert card["chi_last_100"] > 0.5
    forces = load_policy(tmp_path / "run").act(np.array([[1.0, 0, 0, 0, 0, 0], [0, -1.0, 0, 0, 0, 0]]))
    assert forces.shape == (2, 3) and (np.linalg.norm(forces, axis=1) <= 5.0 + 1e-9).all()


def test_ctrl_c_checkpoints_and_resume_continues(tmp_path):
    out = tmp_path / "run"
    calls = []

    def interrupt(row):
        calls.append(row["env_steps"])
        if len(calls) == 3:
            raise KeyboardInterrupt

    cfg = TrainConfig(backend="mujoco", max_steps=10**6, log_every_s=0.0, checkpoint_every_s=0,
                      env=EnvConfig(joint="prismatic", frame="world"))
    with pytest.raises(KeyboardInterrupt):
        Trainer(cfg, out, progress=interrupt).run()
    card = json.loads((out / "run_card.json").read_text())
    assert card["status"] == "interrupted" and card["env_steps"] == calls[-1]  # nothing after the last step lost
    steps = card["env_steps"]
    card = train_cli(out, "--resume", "--max-steps", str(steps + 1440))
    assert card["status"] == "max_steps" and card["env_steps"] == steps + 1440
    assert card["resumed_at_env_steps"] == [steps] and card["episodes"] > 0


def test_killed_run_loses_at_most_one_checkpoint_interval(tmp_path):
    out = tmp_path / "run"
    interval = 480
    cmd = [sys.executable, "-m", "flexbench.cli.main", "train", "--out", str(out), "--joint", "revolute",
           "--frame", "world", "--threads", "1", "--checkpoint-every", "0", "--checkpoint-every-steps", str(interval)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ})
    card_path, deadline = out / "run_card.json", time.time() + 120
    try:
        while time.time() < deadline:
            time.sleep(0.2)
            if card_path.exists() and json.loads(card_path.read_text())["env_steps"] >= 2 * interval:
                break
        else:
            pytest.fail("no second checkpoint within 120 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    saved = json.loads(card_path.read_text())
    assert saved["status"] == "running" and saved["env_steps"] >= 2 * interval
    card = train_cli(out, "--resume", "--max-steps", str(saved["env_steps"] + 1440))
    # the resumed run starts from the last checkpoint: nothing before it was lost (the card is written just after
    # its checkpoint, so a kill between the two leaves the card one interval behind the checkpoint it resumes from)
    assert card["resumed_at_env_steps"] in ([saved["env_steps"]], [saved["env_steps"] + interval])
    assert card["env_steps"] == saved["env_steps"] + 1440 and card["status"] == "max_steps"
    assert card["episodes"] > saved["episodes"] and card["updates"] > saved["updates"]
    curve = np.genfromtxt(out / "learning_curve.csv", delimiter=",", names=True)
    assert curve["env_steps"][0] < saved["env_steps"] < curve["env_steps"][-1]


def test_objects_option_and_bad_runs_give_clear_errors(tmp_path):
    from flexbench.runs import RunError
    from flexbench.learn.train import resolve_objects
    from flexbench.objects.mesh import ObjectError
    from flexbench.objects.splits import DEFAULT_MANIFEST

    assert [o.anno_id for o in resolve_objects("train", "revolute")] == ["microwave_s1_000", "dishwasher_s1_000"]
    assert len(resolve_objects(f"{DEFAULT_MANIFEST}:test", "prismatic")) == 6
    folder = DEFAULT_MANIFEST.parent / "default" / "cabinet_s2_001"
    assert [o.anno_id for o in resolve_objects(str(folder), "prismatic")] == ["cabinet_s2_001"]
    with pytest.raises(ObjectError, match="no FLEX target: no revolute movable joint"):
        resolve_objects(str(folder), "revolute")
    shutil.copytree(DEFAULT_MANIFEST.parent / "default" / "microwave_s2_000", tmp_path / "mine" / "microwave")
    assert [o.anno_id for o in resolve_objects(str(tmp_path / "mine"), "revolute")] == ["microwave_s2_000"]
    with pytest.raises(RunError, match="none has a prismatic target joint"):
        resolve_objects(str(tmp_path / "mine"), "prismatic")
    runner = CliRunner()
    out = tmp_path / "run"
    assert runner.invoke(app, ["train", "--out", str(out), "--max-steps", "24", "--checkpoint-every", "0"]).exit_code == 0
    again = runner.invoke(app, ["train", "--out", str(out)])
    assert again.exit_code == 2 and "already holds a run; pass --resume" in again.output
    missing = runner.invoke(app, ["train", "--out", str(tmp_path / "new"), "--resume"])
    assert missing.exit_code == 2 and "run_card.json: missing" in missing.output
