"""A policy on its own: its parameters and its compiled functions, written to a folder that acts without
the run folder, the trainers or the training code (jax.export).

    export_policy(load_policy("runs/cartpole", 0), "cartpole-agent-0")   # what psrl-export writes
    policy = load_exported("cartpole-agent-0")                          # needs no run folder, no trainers
    policy.act(obs); policy.predict_state(obs); policy.spec["action_space"]

The folder holds params.npz (the network's parameters: no replay buffer, no optimiser state),
act.jaxexport and predict_state.jaxexport (the functions serialised by jax.export, their batch
dimension symbolic, taking the parameters and a batch of observations) and spec.json (the
observation's shape and dtype, the action space, the state's names, the method and the config).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax.traverse_util import flatten_dict, unflatten_dict

PARAMS, SPEC = "params.npz", "spec.json"
FUNCTIONS = ("act", "predict_state")


def as_batch(obs, shape, what: str) -> tuple[jax.Array, bool]:
    """One observation of `shape` or a batch [B, *shape] of them -> (a batch, whether it was one).
    ValueError naming `what` (the observations' owner) for any other shape."""
    obs, shape = jnp.asarray(obs), tuple(shape)
    if obs.shape == shape:
        return obs[None], True
    if obs.shape[1:] != shape:
        raise ValueError(f"{what} are {shape} (or a batch of them); got {obs.shape}")
    return obs, False


def _action_space(space) -> dict:
    if hasattr(space, "n"):
        return {"kind": "discrete", "n": int(space.n)}
    return {"kind": "box", "shape": list(space.shape), "low": np.broadcast_to(space.low, space.shape).tolist(),
            "high": np.broadcast_to(space.high, space.shape).tolist()}


def export_policy(policy, out: str | Path) -> Path:
    """Write `policy` (a policy.Policy) to the folder `out` (module docstring). ValueError for an agent
    that acts on the true state at its point of training (policy-first before its switch): exported,
    it would need s."""
    from psrl_jax import __version__
    from psrl_jax.config import to_dict

    if policy.reads_true_state() and policy.method.pixels:
        raise ValueError("this policy-first agent acts on the true state until its switch: export it after")
    config, env = policy.config, policy.env
    functions = {"act": lambda params, obs: policy.apply(params, obs)[0],
                 "predict_state": lambda params, obs: policy.apply(params, obs)[1]}
    space = env.observation_space()
    batch = jax.export.symbolic_shape("batch")[0]
    obs = jax.ShapeDtypeStruct((batch, *space.shape), jnp.dtype(space.dtype))
    params = jax.tree.map(lambda p: jax.ShapeDtypeStruct(p.shape, p.dtype), policy.params)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, fn in functions.items():
        if name == "predict_state" and not policy.has_state_predictor:
            continue
        (out / f"{name}.jaxexport").write_bytes(jax.export.export(jax.jit(fn))(params, obs).serialize())
    np.savez(out / PARAMS, **flatten_dict(jax.device_get(policy.params), sep="/"))
    spec = {"env": config.env, "method": config.method, "algo": config.algo,
            "observation": {"shape": list(space.shape), "dtype": str(jnp.dtype(space.dtype))},
            "action_space": _action_space(env.action_space()), "state_names": list(env.state_names),
            "predicts_state": policy.has_state_predictor, "agent": policy.agent, "index": policy.index,
            "evals_done": policy.evals_done, "num_evals": config.num_evals, "psrl_jax": __version__,
            "jax": jax.__version__, "config": to_dict(config)}
    (out / SPEC).write_text(json.dumps(spec, indent=1))
    return out


class ExportedPolicy:
    """A policy read back from export_policy's folder: act and predict_state as the live one's."""

    def __init__(self, folder: str | Path):
        folder = Path(folder)
        missing = [n for n in (SPEC, PARAMS, "act.jaxexport") if not (folder / n).is_file()]
        if missing:
            raise ValueError(f"{folder} holds no exported policy (no {', '.join(missing)}): write one with psrl-export")
        self.spec = json.loads((folder / SPEC).read_text())
        with np.load(folder / PARAMS) as data:
            self.params = jax.tree.map(jnp.asarray, unflatten_dict({k: data[k] for k in data.files}, sep="/"))
        self._functions = {name: jax.export.deserialize(bytearray((folder / f"{name}.jaxexport").read_bytes()))
                           for name in FUNCTIONS if (folder / f"{name}.jaxexport").is_file()}

    def _call(self, name: str, obs):
        obs = jnp.asarray(obs, self.spec["observation"]["dtype"])
        batch, single = as_batch(obs, self.spec["observation"]["shape"], "observations")
        out = self._functions[name].call(self.params, batch)
        return out[0] if single else out

    def act(self, obs):
        """The action for one observation or a batch of them."""
        return self._call("act", obs)

    def predict_state(self, obs):
        """g(o) in the units of s; None for methods without g."""
        return self._call("predict_state", obs) if "predict_state" in self._functions else None


def load_exported(folder: str | Path) -> ExportedPolicy:
    return ExportedPolicy(folder)
