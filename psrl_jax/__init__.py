"""psrl-jax: PSRL-K from pixels in JAX. Importing it joins jax.distributed when this process
is one of several (see psrl_jax.distributed), before gymnax's import starts an XLA backend.

    policy = psrl_jax.load_policy("runs/cartpole", agent=0)   # a trained agent, to act with
"""

import importlib.abc
import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version as _version
from pathlib import Path

from psrl_jax import distributed as _distributed

try:
    __version__ = _version("psrl-jax")
except PackageNotFoundError:  # a checkout that was not installed
    __version__ = "0+unknown"


class _CheckoutPackages(importlib.abc.MetaPathFinder):
    """psrl_jax.envs and psrl_jax.configs from the folders envs/ and configs/ beside this package, for a
    checkout used without installing it (PYTHONPATH=.); an install maps them itself (pyproject.toml)."""

    def __init__(self, root: Path):
        self.folders = {f"{__name__}.{name}": root / name for name in ("envs", "configs")}

    def find_spec(self, fullname, path=None, target=None):
        folder = self.folders.get(fullname)
        if folder is None:
            return None
        return importlib.util.spec_from_file_location(fullname, folder / "__init__.py",
                                                      submodule_search_locations=[str(folder)])


_root = Path(__file__).resolve().parent.parent
if not (Path(__file__).parent / "envs").is_dir() and (_root / "envs" / "__init__.py").is_file() \
        and (_root / "configs" / "__init__.py").is_file():
    sys.meta_path.append(_CheckoutPackages(_root))  # after the import system's own finders: an install wins

_distributed.initialize()


def load_policy(run_dir, agent: int = 0):
    """A trained agent of a run folder, to act with (psrl_jax.policy.load_policy)."""
    from psrl_jax.policy import load_policy as load

    return load(run_dir, agent)
