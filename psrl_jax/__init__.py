"""psrl-jax: PSRL-K from pixels in JAX. Importing it joins jax.distributed when this process
is one of several (see psrl_jax.distributed), before gymnax's import starts an XLA backend."""

from psrl_jax import distributed as _distributed

_distributed.initialize()
