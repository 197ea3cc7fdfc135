"""python -m psrl_jax.bench: the chunked-run and grid-scaling benchmarks, on a tiny config."""

from __future__ import annotations

import json

from psrl_jax import bench, runner
from psrl_jax.config import make_config

TINY = {"image_size": 16, "frame_stack": 2, "conv": [[8, 4, 2]], "hidden": 16, "num_envs": 2, "eval_envs": 2,
        "buffer_size": 64, "batch_size": 8, "learning_starts": 16, "target_every": 8, "eps_decay_steps": 64,
        "num_evals": 2, "total_steps": 96}
SETS = [f"--set={k}={json.dumps(v)}" for k, v in TINY.items()]


def test_chunks_fills_twice_the_memory_and_finds_the_chunks_equal_to_runs_by_hand(tmp_path, monkeypatch, capsys):
    config = make_config("cartpole", overrides=TINY)
    per_agent = runner.agent_bytes(config, runner.TRAINERS["ddqn"].make_train(config))
    monkeypatch.setattr(runner, "device_memory_bytes", lambda: int(1.05 * per_agent / runner.MEMORY_FRACTION))
    assert bench.main(["chunks", "--json", str(tmp_path / "c.json"), *SETS]) == 0
    figures = json.loads((tmp_path / "c.json").read_text())
    # one agent fits in 70% of the memory; twice the memory holds 2 x 1.05 / 0.7 = 3 agents: 3 groups of 1
    assert figures["agents"] == 3 and figures["whole"]["groups"] == 3 and figures["whole"]["chunk"] == 1
    assert figures["memory_factor"] >= 2 and figures["equal"] == [True, True, True]
    assert [part["agents"] for part in figures["by_hand"]] == [1, 1, 1]
    assert "every agent's metrics equal the chunks run by hand" in capsys.readouterr().out


def test_scaling_times_the_seeds_alone_and_the_grid(tmp_path):
    assert bench.main(["scaling", "--grid", "k=0,1", "--seeds", "1", "--json", str(tmp_path / "s.json"), *SETS]) == 0
    figures = json.loads((tmp_path / "s.json").read_text())
    assert figures["base"]["agents"] == 1 and figures["grid"]["agents"] == 2
    assert figures["run_ratio"] == figures["grid"]["run_s"] / figures["base"]["run_s"] > 0


def test_a_key_that_changes_shapes_is_refused(capsys):
    assert bench.main(["scaling", "--grid", "image_size=16,32"]) == 2
    assert "cannot sweep 'image_size'" in capsys.readouterr().err
