"""Agents sharded over several devices (4 CPU devices forced by XLA_FLAGS in a child process) train as
the same agents on one device: agent for agent, the first evaluation's metrics agree to float rounding,
and the env steps and epsilon of every evaluation exactly. Later evaluations are not compared: the
products of a group batched otherwise round otherwise, and training amplifies it (measured in
docs/training.md#several-gpus-and-hosts)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import TINY_DDQN, train_agents

from psrl_jax.config import make_config

ROOT = Path(__file__).resolve().parent.parent
CHILD = """
import sys, jax, numpy as np
from psrl_jax.agents import agent_grid
from psrl_jax.config import make_config
from psrl_jax.runner import run_agents
assert jax.device_count() == 4, jax.devices()
config = make_config("cartpole", overrides=eval(sys.argv[2]))
result = run_agents(config, agent_grid(config, {"k": [0, 2]}, seeds=3), chunk=int(sys.argv[3]))
np.savez(sys.argv[1], groups=result.groups, chunk=result.group_size, **result.metrics)
"""


def test_sharded_runs_equal_the_unsharded_run(tmp_path):
    config = make_config("cartpole", overrides=TINY_DDQN)
    reference = train_agents(config, {"k": [0, 2]}, seeds=3)
    assert reference.groups == 1
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu",
           "XLA_FLAGS": os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"}
    # chunk 3 is rounded up to 4, one agent per device: two groups, the second half padding.
    path = tmp_path / "sharded.npz"
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), repr(TINY_DDQN), "3"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    with np.load(path) as sharded:
        assert int(sharded["groups"]) == 2 and int(sharded["chunk"]) == 4
        for name, value in reference.metrics.items():
            np.testing.assert_allclose(sharded[name][:, 0], value[:, 0], rtol=1e-5, atol=1e-6, err_msg=name)
        for name in ("env_steps", "epsilon"):  # the schedules, which no rounding reaches
            np.testing.assert_array_equal(sharded[name], reference.metrics[name], err_msg=name)
