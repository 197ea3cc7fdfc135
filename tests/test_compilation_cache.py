"""The compilation cache every command uses: where it is, how it is turned off, and that it keeps and
loads what is compiled while it is active."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_DDQN, TINY_PPO, sets
from jax.experimental.compilation_cache import compilation_cache as jax_cache

from psrl_jax import train
from psrl_jax.compilation_cache import ENV_VAR, chosen_folder, keep_compiled


@pytest.fixture
def no_jax_cache():
    """As a user who set no cache for JAX (the suite sets one in conftest.py)."""
    chosen = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    jax_cache.reset_cache()
    yield
    jax.config.update("jax_compilation_cache_dir", chosen)
    jax_cache.reset_cache()


def test_the_folder_is_the_users_cache_unless_jax_has_one_or_it_is_turned_off(no_jax_cache, monkeypatch, tmp_path):
    monkeypatch.delenv(ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert chosen_folder() == tmp_path / "xdg" / "psrl-jax" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert chosen_folder() == Path.home() / ".cache" / "psrl-jax" / "xla"
    assert chosen_folder(off=True) is None  # --no-compile-cache
    for off in ("off", "0", "False", "no"):
        monkeypatch.setenv(ENV_VAR, off)
        assert chosen_folder() is None
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "mine"))
    assert chosen_folder() == tmp_path / "mine"
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "jax's"))
    assert chosen_folder() == tmp_path / "jax's"  # the user's choice for JAX wins
    assert chosen_folder(off=True) == tmp_path / "jax's"


def test_the_plan_says_where_programs_are_kept_and_how_to_turn_that_off(capsys, monkeypatch, tmp_path):
    args = ["--env", "pendulum", "--dry-run", *sets(TINY_PPO)]
    assert train.main(args) == 0
    assert (f"compiled programs are kept in {jax.config.jax_compilation_cache_dir} (off: --no-compile-cache or "
            f"{ENV_VAR}=off)") in capsys.readouterr().out


def test_no_compile_cache_keeps_nothing(no_jax_cache, capsys, monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "cache"))
    assert train.main(["--env", "pendulum", "--no-compile-cache", "--out", str(tmp_path / "run"), "--seeds", "1",
                       "--no-progress", *sets(TINY_PPO)]) == 0
    assert "compiled programs are not kept (the compilation cache is off)" in capsys.readouterr().out
    assert not (tmp_path / "cache").exists()


def test_jax_keeps_a_program_compiled_inside_keep_compiled_in_its_folder(no_jax_cache, tmp_path):
    """A program compiled inside keep_compiled is written to its folder, and compiled again (JAX's
    in-memory caches cleared, as in a new process) is loaded from there; outside, nothing is kept."""
    hits = []
    jax.monitoring.register_event_listener(
        lambda event, **_: hits.append(event) if event == "/jax/compilation_cache/cache_hits" else None)

    def program(x):
        return jnp.cos(x) * 7.25 + jnp.arange(13.0)

    with keep_compiled(tmp_path / "kept"):
        jax.jit(program).lower(1.0).compile()
        written = list((tmp_path / "kept").glob("jit_program-*"))
        assert len(written) == 1 and not hits
        jax.clear_caches()
        jax.jit(program).lower(1.0).compile()
        assert len(hits) == 1
    assert jax.config.jax_compilation_cache_dir is None
    with keep_compiled(None):  # the cache turned off
        assert jax.config.jax_compilation_cache_dir is None


def test_a_rerun_loads_its_programs_without_tracing_them_and_trains_the_same(no_jax_cache, monkeypatch, tmp_path):
    """Inside keep_compiled a run's programs are kept whole under programs/; a second run of the same
    config (JAX's in-memory caches cleared, as in a new process) loads them: nothing is traced (the
    jitted functions are never made), and its agents train to the same metrics. A program file cut short
    is deleted and the programs compiled again; those come from JAX's cache, so they are not kept (such
    an executable does not serialise whole again)."""
    from conftest import train_agents

    from psrl_jax import executable_cache, programs
    from psrl_jax.config import make_config

    config = make_config("cartpole", overrides={**TINY_DDQN, "method": "true-state"})
    with keep_compiled(tmp_path / "kept"):
        first = train_agents(config, seeds=2)
        (kept,) = (tmp_path / "kept" / "programs").glob("*.pkl")
        jax.clear_caches()
        made = programs._jitted
        monkeypatch.setattr(programs, "_jitted", lambda *a: pytest.fail("the kept programs were traced again"))
        second = train_agents(config, seeds=2)
        for name, values in first.metrics.items():
            np.testing.assert_array_equal(second.metrics[name], values, err_msg=name)
        monkeypatch.setattr(programs, "_jitted", made)
        kept.write_bytes(kept.read_bytes()[:100])
        jax.clear_caches()
        third = train_agents(config, seeds=2)
        np.testing.assert_array_equal(third.metrics["return"], first.metrics["return"])
        assert not kept.exists()
    devices = jax.devices()
    other = make_config("cartpole", overrides={**TINY_DDQN, "method": "true-state", "lr": 3e-4})
    keys = {executable_cache.program_key(c, size, devices, options)
            for c, size, options in ((config, 2, None), (other, 2, None), (config, 4, None),
                                     (config, 2, {"xla_gpu_deterministic_ops": True}))}
    assert len(keys) == 4 and executable_cache.program_key(config, 2, devices, None) in keys
