"""python -m psrl_jax.bench: the chunked-run and grid-scaling benchmarks, on a tiny config."""

from __future__ import annotations

import json
import math

from conftest import TINY_DDQN, sets

from psrl_jax import bench, ddqn, memory
from psrl_jax.benchmarks import kernel_table
from psrl_jax.config import make_config
from psrl_jax.trainers import make_trainer

TINY = {**TINY_DDQN, "total_steps": 96}
SETS = sets(TINY)


def test_chunks_fills_twice_the_memory_and_finds_the_chunks_equal_to_runs_by_hand(tmp_path, monkeypatch, capsys):
    config = make_config("cartpole", overrides=TINY)
    per_agent = memory.agent_bytes(config, make_trainer(config))
    monkeypatch.setattr(memory, "device_memory_bytes", lambda: int(1.05 * per_agent / memory.MEMORY_FRACTION))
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
    for run in (figures["base"], figures["grid"]):  # the wall time holds the compile and the run, timed apart
        assert run["groups"] == 1 and run["wall_s"] >= run["compile_s"] + run["run_s"] and run["run_s"] > 0


def test_a_key_that_changes_shapes_is_refused(capsys):
    assert bench.main(["scaling", "--grid", "image_size=16,32"]) == 2
    assert "cannot sweep 'image_size'" in capsys.readouterr().err


def _trace(with_streams: bool):
    """A hand-made trace: a host process, a device process with a kernel stream and an "XLA Ops"
    line that covers the same time, and a second stream."""
    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/host:CPU"}},
            {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/device:GPU:0"}}]
    if with_streams:
        meta += [{"ph": "M", "name": "thread_name", "pid": 2, "tid": 7, "args": {"name": "Stream #7(compute)"}},
                 {"ph": "M", "name": "thread_name", "pid": 2, "tid": 9, "args": {"name": "XLA Ops"}},
                 {"ph": "M", "name": "thread_name", "pid": 2, "tid": 8, "args": {"name": "Stream #8(copy)"}}]
    kernels = [{"ph": "X", "pid": 2, "tid": 7, "name": "gemm", "ts": 100.0, "dur": 30.0},
               {"ph": "X", "pid": 2, "tid": 7, "name": "fusion", "ts": 140.0, "dur": 10.0},
               {"ph": "X", "pid": 2, "tid": 8, "name": "gemm", "ts": 200.0, "dur": 50.0}]
    ops = [{"ph": "X", "pid": 2, "tid": 9, "name": "dot.1", "ts": 100.0, "dur": 30.0}] if with_streams else []
    host = [{"ph": "X", "pid": 1, "tid": 1, "name": "gemm", "ts": 0.0, "dur": 999.0}]
    return meta + kernels + ops + host


def test_kernel_table_sums_the_device_streams_kernels_by_name_per_update():
    table = kernel_table(_trace(True), updates=2)
    # by hand: gemm 30 + 50 us, fusion 10 us, over 2 updates; span 100 .. 250 us; the host and XLA Ops lines left out
    assert table["kernels"] == 1.5 and table["busy_ms"] == 0.045 and table["span_ms"] == 0.075
    assert table["top"] == [{"name": "gemm", "us": 40.0, "calls": 1.0}, {"name": "fusion", "us": 5.0, "calls": 0.5}]
    assert kernel_table(_trace(False), updates=1, top=1)["top"] == [{"name": "gemm", "us": 80.0, "calls": 2.0}]
    empty = kernel_table(_trace(False)[:1] + _trace(False)[-1:], updates=1)
    assert empty["kernels"] == 0 and empty["top"] == [] and math.isnan(empty["span_ms"])


def test_profile_on_the_cpu_reports_the_wall_time_per_update(tmp_path, capsys):
    assert bench.main(["profile", "--seeds", "2", "--json", str(tmp_path / "p.json"), *SETS]) == 0
    figures = json.loads((tmp_path / "p.json").read_text())
    config = make_config("cartpole", overrides=TINY)
    assert figures["updates"] == ddqn.budget(config)["updates_per_eval"]
    assert figures["wall_ms"] > 0 and figures["kernels"] == 0
    assert "no device kernels" in capsys.readouterr().out
