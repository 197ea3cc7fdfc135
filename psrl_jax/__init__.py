"""psrl-jax: PSRL-K from pixels in JAX. Importing it joins jax.distributed when this process
is one of several (see psrl_jax.distributed), before gymnax's import starts an XLA backend.

    policy = psrl_jax.load_policy("runs/cartpole", agent=0)   # a trained agent, to act with
"""

from importlib.metadata import PackageNotFoundError, version as _version

from psrl_jax import distributed as _distributed

try:
    __version__ = _version("psrl-jax")
except PackageNotFoundError:  # a checkout that was not installed
    __version__ = "0+unknown"

_distributed.initialize()


def load_policy(run_dir, agent: int = 0):
    """A trained agent of a run folder, to act with (psrl_jax.policy.load_policy)."""
    from psrl_jax.policy import load_policy as load

    return load(run_dir, agent)
