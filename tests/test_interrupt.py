"""A Ctrl-C whose KeyboardInterrupt was swallowed (raised inside a destructor, say) still stops training: the signal
handler also sets a flag that the training loop checks every iteration, and the run is checkpointed as
interrupted."""

from __future__ import annotations

import os
import signal

import pytest

from flexbench.envs.force_space import EnvConfig
from flexbench.learn import interrupt
from flexbench.learn.train import TrainConfig, Trainer
from flexbench.runs import INTERRUPTED, read_card


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the swallowed interrupt, on purpose
def test_a_swallowed_ctrl_c_still_stops_training_and_checkpoints(tmp_path):
    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        interrupt.install()

        class SwallowsInterrupts:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGINT)  # delivered here: Python prints it as ignored and drops it

        SwallowsInterrupts()
        assert interrupt.requested.is_set()
        config = TrainConfig(backend="mujoco", max_steps=20_000, checkpoint_every_s=0,
                             env=EnvConfig(joint="prismatic", num_envs=4))
        with pytest.raises(KeyboardInterrupt):
            Trainer(config, tmp_path / "run").run()
        card = read_card(tmp_path / "run")
        assert card["status"] == INTERRUPTED and card["env_steps"] < 20_000
    finally:
        interrupt.requested.clear()
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
