"""Methods of the paper as switches over one network and one loss.

| method          | policy input                   | losses                                      |
| --------------- | ------------------------------ | ------------------------------------------- |
| psrl            | [g(o), h(o)]                   | RL + beta * MSE(g(o), s)                    |
| e2e-bottleneck  | [g(o), h(o)], same as psrl     | RL only (beta forced to 0)                  |
| e2e             | CNN(o) features, no bottleneck | RL only                                     |
| true-state      | s (no pixels)                  | RL only                                     |
| adqn (DDQN)     | Q(o, a) acts; critic Q(o, s, a) | asymmetric DQN (losses.adqn_loss)          |
| appo (PPO)      | actor pi(o); critic V(o, s)    | PPO with the asymmetric critic              |
| repr-first      | [g(o), h(o)]                   | supervised only until pretrain_frac, then g frozen and RL only |
| policy-first    | s until pretrain_frac, then [g(o), h(o)] | RL on s until pretrain_frac, then pi~ frozen and supervised only |

The two-stage methods switch inside the jitted loop: `phase` gives traced loss weights and
freezing switches from the training progress, so the switch point `pretrain_frac` is a
traced hyperparameter and 0.5, 0.25 and 0.1 run vmapped in one program.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class Method(NamedTuple):
    name: str
    pixels: bool  # the agent sees frame stacks (else the true state)
    bottleneck: bool  # heads read [g, h] (else the encoder's features, or s)
    supervised: bool  # beta * supervised loss on g (else beta is forced to 0)
    asymmetric: bool = False  # the critic also reads s (adqn, appo)
    pretrain: str | None = None  # "repr" or "policy": a two-stage method
    algo: str | None = None  # the only algorithm the method exists for, if one


METHODS = {
    "psrl": Method("psrl", pixels=True, bottleneck=True, supervised=True),
    "e2e-bottleneck": Method("e2e-bottleneck", pixels=True, bottleneck=True, supervised=False),
    "e2e": Method("e2e", pixels=True, bottleneck=False, supervised=False),
    "true-state": Method("true-state", pixels=False, bottleneck=False, supervised=False),
    "adqn": Method("adqn", pixels=True, bottleneck=False, supervised=False, asymmetric=True, algo="ddqn"),
    "appo": Method("appo", pixels=True, bottleneck=False, supervised=False, asymmetric=True, algo="ppo"),
    "repr-first": Method("repr-first", pixels=True, bottleneck=True, supervised=True, pretrain="repr"),
    "policy-first": Method("policy-first", pixels=True, bottleneck=True, supervised=True, pretrain="policy"),
}


class Phase(NamedTuple):
    """What trains at one point of training (traced scalars).

    rl, supervised: f32 weights of the RL loss and of beta * supervised loss;
    state_input: bool, the heads read s instead of g(o) (policy-first pretraining);
    freeze_torso, freeze_heads: bool, keep the CNN and g (torso) or the heads unchanged;
    rl_start: f32, fraction of training at which RL starts (DDQN's epsilon schedule runs from it).
    """

    rl: jnp.ndarray
    supervised: jnp.ndarray
    state_input: jnp.ndarray
    freeze_torso: jnp.ndarray
    freeze_heads: jnp.ndarray
    rl_start: jnp.ndarray


def phase(method: Method, pretrain_frac, progress) -> Phase:
    """The phase of `method` at `progress` (f32[], env steps / total steps) for a switch at
    `pretrain_frac` (f32[]). One-stage methods are in the same phase throughout."""
    pre = jnp.asarray(progress) < pretrain_frac
    one, no = jnp.float32(1.0), jnp.bool_(False)
    if method.pretrain == "repr":  # g learns from s first; then g is frozen and RL trains the heads
        return Phase(rl=(~pre).astype(jnp.float32), supervised=pre.astype(jnp.float32), state_input=no,
                     freeze_torso=~pre, freeze_heads=no, rl_start=jnp.asarray(pretrain_frac, jnp.float32))
    if method.pretrain == "policy":  # pi~ learns on s first; then pi~ is frozen and g learns to feed it
        return Phase(rl=pre.astype(jnp.float32), supervised=(~pre).astype(jnp.float32), state_input=pre,
                     freeze_torso=no, freeze_heads=~pre, rl_start=jnp.float32(0.0))
    return Phase(rl=one, supervised=one, state_input=no, freeze_torso=no, freeze_heads=no, rl_start=jnp.float32(0.0))
