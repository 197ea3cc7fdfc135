"""Export a trained agent's policy on its own: parameters, act and predict_state (jax.export), spec.json.

    python -m psrl_jax.export runs/cartpole --agent 0 --out cartpole-agent-0
    psrl-export runs/cartpole --agent 3

What the folder holds, and how to load it without psrl-jax's trainers: portable.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

from psrl_jax import cli
from psrl_jax.config import ConfigError
from psrl_jax.policy import load_policy
from psrl_jax.portable import export_policy
from psrl_jax.run_folder import unfinished


def build_parser():
    p = cli.parser("python -m psrl_jax.export", __doc__.split("\n")[0])
    p.add_argument("run", help="a run's folder (train's or sweep's --out, a reproduce cell), finished or not")
    p.add_argument("--agent", type=int, default=0, help="the agent to export (metrics.csv's agent; default 0)")
    p.add_argument("--out", default=None, help="folder to write (default: RUN/export-agent-NNN)")
    return p


def main(argv=None) -> int:
    return cli.run_command(build_parser(), argv, _export, errors=(ConfigError, ValueError))


def _export(a) -> int:
    policy = load_policy(a.run, a.agent)
    out = Path(a.out) if a.out else Path(a.run) / f"export-agent-{a.agent:03d}"
    export_policy(policy, out)
    when = unfinished(policy.evals_done, policy.config.num_evals)
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"wrote {out}/ ({size / 2**20:.2f} MiB): {', '.join(sorted(f.name for f in out.iterdir()))}"
          + (f"; {when}" if when else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
