"""How well each agent's g(o) reads each dimension of the true state, on its own held-out episodes:
g's MSE, the variance of s, the share of it g explains, g's correlation with s, and the linear
probe of Table 1 (state_probe.py), printed and written as JSON to OUT (default RUN/probe-report.json).

    python -m psrl_jax.probe runs/cartpole --agent 0 1 --episodes 32 --seed 0
"""

from __future__ import annotations

import argparse
import sys

from psrl_jax import cli
from psrl_jax.state_probe import format_report, probe_report


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m psrl_jax.probe",
                                description="How well each agent's g(o) reads each dimension of the true state.")
    p.add_argument("run", help="a run's folder (train's or sweep's --out, a reproduce cell), finished or not")
    p.add_argument("--agent", type=int, nargs="+", default=None, help="agents to probe (metrics.csv's agent; default all)")
    p.add_argument("--episodes", type=int, default=32, help="held-out episodes per agent (as many again fit the probe)")
    p.add_argument("--seed", type=int, default=0, help="picks the episodes")
    p.add_argument("--out", default=None, help="JSON file to write (default: RUN/probe-report.json)")
    return p


def main(argv=None) -> int:
    return cli.run_command(build_parser(), argv, _probe)


def _probe(a) -> int:
    result = probe_report(a.run, a.agent, a.episodes, a.seed, a.out)
    print(format_report(result))
    print(f"wrote {result['file']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
