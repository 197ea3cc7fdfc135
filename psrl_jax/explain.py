"""Explain trained agents' policies in terms of the state: policy maps, sensitivity, distilled trees.

Per agent: what its policy does over planes of the state (policy maps), which dimensions it reads
(sensitivity), and decision trees distilled from it, scored against it and run in the env as the
policy (explanation.py says how), written to OUT (default RUN/explain/).

    python -m psrl_jax.explain runs/cartpole                       # every agent: runs/cartpole/explain/
    python -m psrl_jax.explain runs/cartpole --agent 0 --episodes 32 --dims theta,theta_dot --depth 3
"""

from __future__ import annotations

import argparse
import sys

from psrl_jax import cli
from psrl_jax.explanation import explain_run, format_summary


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m psrl_jax.explain", description=__doc__.split("\n")[0])
    p.add_argument("run", help="a run's folder (train's or sweep's --out, a reproduce cell), finished or not")
    p.add_argument("--agent", type=int, nargs="+", default=None, help="agents to explain (metrics.csv's agent; "
                   "default all)")
    p.add_argument("--episodes", type=int, default=32, help="episodes per agent: the tree is fitted on the first "
                   "half and scored on the rest, and run as the policy for as many")
    p.add_argument("--dims", default=None, help="the plane of the policy map, two dimensions of the state as a,b "
                   "(default: the two pairs the policy is most sensitive to)")
    p.add_argument("--depth", type=int, default=3, help="the distilled tree's largest depth (trees of depth 1 to 8 "
                   "are scored too, in explain.json)")
    p.add_argument("--dagger", type=int, default=0, help="rounds of DAgger with VIPER's weights: each tree acts, "
                   "the agent labels the states it meets (weighted by its Q margin), and the tree is fitted again "
                   "on them too (default 0: the agent's own episodes alone)")
    p.add_argument("--seed", type=int, default=0, help="picks the episodes")
    p.add_argument("--out", default=None, help="folder to write to (default: RUN/explain)")
    return p


def main(argv=None) -> int:
    return cli.run_command(build_parser(), argv, _explain)


def _explain(a) -> int:
    result = explain_run(a.run, a.agent, a.episodes, a.dims, a.depth, a.seed, a.out, a.dagger)
    print(format_summary(result))
    print(f"wrote {', '.join(result['files'])} and agent-NNN/ (maps, sensitivity, rules.txt, tree.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
