"""Environment throughput: physics + render + frame stack, every pixel consumed.

    python -m psrl_jax.envs.bench                                   # all envs, a range of batch sizes
    python -m psrl_jax.envs.bench --envs cartpole --batch 1024,4096 --steps 200 --json bench.json

For each env and batch size B, one jitted program resets B envs and runs `--steps` steps of
uniformly random actions in a `lax.scan`, summing every pixel of every observation into a
checksum (a benchmark that drops part of the frame is optimised away by XLA and reports
nonsense). Prints frames/s (= env steps/s), and the compile time of `reset` + `step`.
gymnax's state-only CartPole runs in the same loop as a baseline.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from . import make, names as registered


def checksum(obs: jax.Array) -> jax.Array:
    """Sum of every element of a batch of observations [B, ...] -> uint32 (mod 2^32).

    Each row is summed in float32 (exact for uint8 frames up to 2^24 / 255 pixels; XLA's
    integer reductions are several times slower on the CPU), then rows are added as uint32.
    """
    rows = jnp.sum(obs.reshape(obs.shape[0], -1), axis=1, dtype=jnp.float32)
    return jnp.sum(rows.astype(jnp.int32).astype(jnp.uint32))


def rollout_checksum(env, batch: int, steps: int):
    """-> run(key) -> uint32 sum (mod 2^32) of all pixels of `steps` vmapped random steps.

    Works for any env with the gymnax-style API, pixel or not (a float obs's row sums are
    truncated to integers: still a function of every element).
    """
    space = env.action_space(env.default_params)

    def run(key):
        key, k_reset = jax.random.split(key)
        _, state = jax.vmap(env.reset)(jax.random.split(k_reset, batch))

        def body(carry, _):
            state, key, acc = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = jax.vmap(space.sample)(jax.random.split(k_act, batch))
            obs, state, *_ = jax.vmap(env.step)(jax.random.split(k_step, batch), state, action)
            return (state, key, acc + checksum(obs)), None

        (_, _, acc), _ = jax.lax.scan(body, (state, key, jnp.uint32(0)), None, steps)
        return acc

    return run


def time_rollout(env, batch: int, steps: int, repeats: int, seed: int = 0) -> dict:
    """Compile, warm up, then time `repeats` runs; -> dict with frames/s (median) and compile s."""
    key = jax.random.key(seed)
    t0 = time.perf_counter()
    run = jax.jit(rollout_checksum(env, batch, steps)).lower(key).compile()
    compile_s = time.perf_counter() - t0
    run(key).block_until_ready()
    times = []
    for i in range(repeats):
        k = jax.random.key(seed + 1 + i)
        t0 = time.perf_counter()
        run(k).block_until_ready()
        times.append(time.perf_counter() - t0)
    t = statistics.median(times)
    return {"batch": batch, "steps": steps, "seconds": t, "frames_per_s": batch * steps / t,
            "scan_compile_s": compile_s}


def api_compile_seconds(env) -> float:
    """Seconds to compile `jit(reset)` + `jit(step)` for one env (no batch axis)."""
    key = jax.random.key(0)
    t0 = time.perf_counter()
    _, state = jax.eval_shape(env.reset, key)
    action = jax.eval_shape(env.action_space(env.default_params).sample, key)
    jax.jit(env.reset).lower(key).compile()
    jax.jit(env.step).lower(key, state, action).compile()
    return time.perf_counter() - t0


class _GymnaxCartPole:
    """gymnax's own CartPole-v1 (state observations) behind the same API, as a baseline."""

    def __init__(self):
        import gymnax

        self._env, self.default_params = gymnax.make("CartPole-v1")
        self.name = "gymnax CartPole-v1 (state)"

    def reset(self, key, params=None):
        return self._env.reset(key, self.default_params)

    def step(self, key, state, action, params=None):
        return self._env.step(key, state, action, self.default_params)

    def action_space(self, params=None):
        return self._env.action_space(self.default_params)

    def observation_space(self, params=None):
        return self._env.observation_space(self.default_params)


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m psrl_jax.envs.bench", description=__doc__.split("\n")[0])
    p.add_argument("--envs", default="all", help=f"comma list of {', '.join(registered())}, or all")
    p.add_argument("--batch", type=_ints, default=[1024, 4096, 16384], help="comma list of batch sizes")
    p.add_argument("--steps", type=int, default=100, help="steps per timed run")
    p.add_argument("--repeats", type=int, default=3, help="timed runs (median reported)")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--frame-stack", type=int, default=4)
    p.add_argument("--no-baseline", action="store_true", help="skip gymnax's state-only CartPole")
    p.add_argument("--json", help="also write the results to this file")
    a = p.parse_args(argv)
    names = registered() if a.envs == "all" else a.envs.split(",")
    try:
        built = [make(n, image_size=a.image_size, frame_stack=a.frame_stack) for n in names]
    except ValueError as e:
        p.error(str(e))
    if not a.no_baseline:
        built.append(_GymnaxCartPole())

    device = jax.devices()[0]
    print(f"device: {device.device_kind} ({jax.default_backend()}), jax {jax.__version__}; "
          f"{a.image_size}x{a.image_size} x {a.frame_stack} frames, {a.steps} steps, median of {a.repeats}")
    print(f"{'env':<28} {'batch':>7} {'frames/s':>14} {'scan compile s':>15}")
    rows = []
    for env in built:
        compile_s = api_compile_seconds(env)
        for b in a.batch:
            r = {"env": env.name, "reset_step_compile_s": compile_s, **time_rollout(env, b, a.steps, a.repeats)}
            rows.append(r)
            print(f"{env.name:<28} {b:>7} {r['frames_per_s']:>14,.0f} {r['scan_compile_s']:>15.2f}", flush=True)
        print(f"{env.name:<28} reset+step compile: {compile_s:.2f} s", flush=True)
    if a.json:
        meta = {"device": device.device_kind, "backend": jax.default_backend(), "jax": jax.__version__,
                "image_size": a.image_size, "frame_stack": a.frame_stack}
        with open(a.json, "w") as f:
            json.dump({"meta": meta, "results": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
