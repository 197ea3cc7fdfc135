"""Benchmarks of the trainer on this machine's accelerator: grid scaling and memory chunks.

    python -m psrl_jax.bench scaling --env cartpole --grid k=0,1,2,4 --grid lr=1e-4,2.5e-4,5e-4,1e-3 --seeds 8
    python -m psrl_jax.bench chunks --env cartpole --set buffer_size=1000000 --total-steps 20000
    python -m psrl_jax.bench profile --env cartpole --seeds 8

`scaling` trains the seeds alone (the config's point), then the whole grid times the seeds, in
one process, and reports each one's compile and run time and the ratio of run times.
`chunks` trains enough agents to fill `--memory-factor` times the device's memory (whole
groups of as many agents as fit), then each group again by hand, and reports whether every
metric of every agent is bit-identical. `profile` traces one evaluation segment of `--seeds`
agents with `jax.profiler` (after one untraced to warm up and one timed) and sums the device's
kernels by name: kernels and kernel-busy time per update, against the wall time per update, and
the largest kernels. None writes checkpoints (a chunked run's replay buffers would take about
as much disk as it needs device memory). `--json FILE` writes the figures; the trainer's
options --method, --algo, --total-steps, --config and --set apply.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax

from psrl_jax import cli, envs, grid_search
from psrl_jax.benchmarks import chunks, profile, scaling
from psrl_jax.config import ConfigError, check_env, config_from_flags, parse_overrides


def _line(name: str, f: dict) -> str:
    return (f"{name}: {f['agents']} agents in {f['groups']} group(s) of {f['chunk']}; wall {f['wall_s']:.1f} s, "
            f"compile {f['compile_s']:.1f} s, run {f['run_s']:.1f} s, {f['env_steps_per_s']:,.0f} env steps/s summed")


def _plain(tree):  # figures for JSON: no metrics arrays
    if isinstance(tree, dict):
        return {k: _plain(v) for k, v in tree.items() if k != "metrics"}
    return [_plain(v) for v in tree] if isinstance(tree, list) else tree


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m psrl_jax.bench", description=__doc__.split("\n")[0])
    p.add_argument("what", choices=("scaling", "chunks", "profile"))
    p.add_argument("--env", default="cartpole", help=f"one of {', '.join(envs.names())}")
    p.add_argument("--method", default=None)
    p.add_argument("--algo", default=None)
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent")
    p.add_argument("--config", default=None, help="YAML config file (default: configs/<env>.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...", help="scaling: the grid")
    p.add_argument("--seeds", type=int, default=8, help="scaling: seeds per grid point; profile: agents")
    p.add_argument("--top", type=int, default=12, help="profile: how many of the largest kernels to list")
    p.add_argument("--memory-factor", type=float, default=2.0, help="chunks: agents' memory / device memory")
    p.add_argument("--json", default=None, metavar="FILE", help="write the figures here")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    with cli.compile_cache(a) as cache:
        return _bench(a, cache)


def _bench(a, cache: str) -> int:
    try:
        check_env(a.env)
        if a.seeds < 1 or a.memory_factor <= 0 or a.top < 0:
            raise ConfigError(f"--seeds must be >= 1, --memory-factor > 0 and --top >= 0; got {a.seeds}, "
                              f"{a.memory_factor}, {a.top}")
        config = config_from_flags(a.env, a.config, parse_overrides(a.set), method=a.method, algo=a.algo,
                                         total_steps=a.total_steps)
        grid = grid_search.check_grid(config, cli.parse_grid(a.grid)) if a.what == "scaling" else None
        if a.what == "profile" and a.seeds % jax.device_count():
            raise ConfigError(f"profile: --seeds ({a.seeds}) must split evenly over the {jax.device_count()} devices")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    device = jax.devices()[0].device_kind
    print(f"{a.what} on {device}: {config.env} / {config.method} / {config.algo}, {config.total_steps:,} env steps "
          f"per agent; {cache}; compiling...", flush=True)
    if a.what == "scaling":
        r = scaling(config, grid, a.seeds)
        print(_line("seeds alone", r["base"]))
        print(_line("grid x seeds", r["grid"]))
        print(f"grid / seeds alone: run time x{r['run_ratio']:.2f}, wall time x{r['wall_ratio']:.2f} "
              f"for x{r['grid']['agents'] / r['base']['agents']:.0f} the agents")
    elif a.what == "profile":
        r = profile(config, a.seeds, a.top)
        print(f"{a.seeds} agents, {r['updates']} updates per segment: {r['wall_ms']:.3f} ms per update (wall, "
              f"evaluation included)")
        if r["kernels"]:
            print(f"device kernels per update: {r['kernels']:.0f}, busy {r['busy_ms']:.3f} ms over a span of "
                  f"{r['span_ms']:.3f} ms ({r['busy_ms'] / r['span_ms']:.0%})")
            for k in r["top"]:
                print(f"  {k['us']:9.1f} us  x{k['calls']:<5.1f} {k['name'][:100]}")
        else:
            print("the trace holds no device kernels (a CPU run): wall time only")
    else:
        r = chunks(config, a.memory_factor)
        print(f"{r['agents']} agents of about {r['per_agent_bytes'] / 2**30:.2f} GiB = {r['memory_factor']:.2f} x the "
              f"device's {r['device_bytes'] / 2**30:.1f} GiB")
        print(_line("chunked", r["whole"]))
        for g, (part, same) in enumerate(zip(r["by_hand"], r["equal"])):
            print(_line(f"group {g} by hand", part) + ("; metrics equal" if same else "; metrics DIFFER"))
        print("every agent's metrics equal the chunks run by hand" if all(r["equal"])
              else "the chunked run differs from the chunks run by hand")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"what": a.what, "device": device, "env": config.env, "total_steps": config.total_steps,
                       **_plain(r)}, f, indent=1)
    return 0 if a.what != "chunks" or all(r["equal"]) else 1


if __name__ == "__main__":
    sys.exit(main())
