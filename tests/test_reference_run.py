"""A tiny run's metrics.csv against the reference file that the code wrote before its library was
reorganised (tests/data/): the CLI, the runner's groups and checkpoints and the writers must give
the same numbers, row for row. The reference was written on an x86-64 CPU with AVX2 under this
suite's XLA flags (conftest.py). On that kind of CPU the file must be equal byte for byte; another
CPU's XLA may round differently (seen in the sixth significant digit with AVX only), so elsewhere
every integer column must be equal and every value within 2e-5 of the reference, with a warning.

PSRL_JAX_WRITE_REFERENCE=1 writes the reference files instead of checking them."""

from __future__ import annotations

import csv
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets

from psrl_jax import train

DATA = Path(__file__).parent / "data"
RUNS = {  # name -> the command line: DDQN in two groups checkpointed at every evaluation; PPO with two betas
    "ddqn": ["--env", "cartpole", "--k", "0,1", "--seeds", "2", "--chunk", "2", *sets({**TINY_DDQN, "checkpoint_every": 1})],
    "ppo": ["--env", "pendulum", "--k", "0", "--beta", "0,1", "--seeds", "2", *sets(TINY_PPO)],
}
INTEGER = ("agent", "seed", "k", "eval", "env_steps")


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("name", RUNS)
def test_a_tiny_run_writes_the_reference_metrics(name, tmp_path):
    out = tmp_path / name
    assert train.main([*RUNS[name], "--out", str(out), "--no-progress"]) == 0
    written, reference = out / "metrics.csv", DATA / f"reference-{name}-metrics.csv"
    if os.environ.get("PSRL_JAX_WRITE_REFERENCE"):
        DATA.mkdir(exist_ok=True)
        reference.write_bytes(written.read_bytes())
        pytest.skip(f"wrote {reference}")
    if written.read_bytes() == reference.read_bytes():
        return
    got, want = _rows(written), _rows(reference)
    assert list(got[0]) == list(want[0]) and len(got) == len(want)
    for g, w in zip(got, want):
        assert [g[c] for c in INTEGER] == [w[c] for c in INTEGER]
        values = [c for c in w if c not in INTEGER]
        np.testing.assert_allclose([float(g[c]) for c in values], [float(w[c]) for c in values], rtol=2e-5,
                                   atol=1e-7, err_msg=f"agent {w['agent']}, evaluation {w['eval']}")
    warnings.warn(f"{name}: metrics.csv agrees with the reference to 2e-5, not byte for byte (another CPU)")
