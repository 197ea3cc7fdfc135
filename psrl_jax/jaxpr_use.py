"""Which inputs of a traced program its outputs need: dead-code analysis over `jax.make_jaxpr`'s
jaxpr (the public `jax.extend.core` types), looking inside scan, while, cond and nested calls.

    used = used_inputs(jax.make_jaxpr(f)(*args).jaxpr)    # one bool per flattened input of f

An input counts as used if any output depends on it; an equation whose outputs are not needed is
dropped unless it has effects. Loops are solved to a fixed point over their carries, so an input
that only feeds a carry nothing reads is dropped too. What it cannot see into, it counts as used.
"""

from __future__ import annotations

from jax.extend.core import ClosedJaxpr, Jaxpr, Var


def _open(jaxpr) -> Jaxpr:
    return jaxpr.jaxpr if isinstance(jaxpr, ClosedJaxpr) else jaxpr


def used_inputs(jaxpr, used_outputs: list[bool] | None = None) -> list[bool]:
    """Per input variable of `jaxpr` (a Jaxpr or ClosedJaxpr), whether the outputs marked in
    `used_outputs` (default: all) depend on it."""
    jaxpr = _open(jaxpr)
    used_outputs = [True] * len(jaxpr.outvars) if used_outputs is None else used_outputs
    live = {v for v, u in zip(jaxpr.outvars, used_outputs) if u and isinstance(v, Var)}
    for eqn in reversed(jaxpr.eqns):
        needed = [v in live for v in eqn.outvars]
        if not any(needed) and not eqn.effects:
            continue
        if eqn.effects:
            needed = [True] * len(eqn.outvars)
        for v, u in zip(eqn.invars, _equation_inputs(eqn, needed)):
            if u and isinstance(v, Var):
                live.add(v)
    return [v in live for v in jaxpr.invars]


def _loop_carries(inputs_for, carry: list[bool]) -> tuple[list[bool], list[bool]]:
    """Fixed point of a loop's carries: inputs_for(carry used) -> (the loop body's other inputs used,
    the carries its used outputs read); -> (other inputs used, carries used)."""
    while True:
        others, read = inputs_for(carry)
        grown = [c or r for c, r in zip(carry, read)]
        if grown == carry:
            return others, carry
        carry = grown


def _scan_sizes(params) -> tuple[int, int]:
    """A scan's numbers of constants and carries: its own parameters up to jax 0.10, the sizes of its
    input tree's first two parts (constants, carries, xs) from 0.11."""
    if "num_consts" in params:
        return params["num_consts"], params["num_carry"]
    consts, carries, _ = params["ft_in"].unpack()
    return len(list(consts)), len(list(carries))


def _equation_inputs(eqn, needed: list[bool]) -> list[bool]:
    """Per input of one equation, whether its `needed` outputs depend on it."""
    name, p = eqn.primitive.name, eqn.params
    if name == "scan":
        nc, nk = _scan_sizes(p)

        def body(carry):
            used = used_inputs(p["jaxpr"], carry + needed[nk:])
            return used[:nc] + used[nc + nk:], used[nc:nc + nk]

        others, carry = _loop_carries(body, needed[:nk])
        return others[:nc] + carry + others[nc:]
    if name == "while":
        cc, bc = p["cond_nconsts"], p["body_nconsts"]

        def body(carry):
            from_body = used_inputs(p["body_jaxpr"], carry)
            from_cond = used_inputs(p["cond_jaxpr"], [True])
            return from_cond[:cc] + from_body[:bc], [b or c for b, c in zip(from_body[bc:], from_cond[cc:])]

        others, carry = _loop_carries(body, list(needed))
        return others + carry
    if name == "cond":
        branches = [used_inputs(b, needed) for b in p["branches"]]
        return [True] + [any(b[i] for b in branches) for i in range(len(eqn.invars) - 1)]
    inner = [v for k, v in p.items() if isinstance(v, (Jaxpr, ClosedJaxpr)) and k in ("jaxpr", "call_jaxpr")]
    if len(inner) == 1 and len(_open(inner[0]).invars) == len(eqn.invars) \
            and len(_open(inner[0]).outvars) == len(eqn.outvars):
        return used_inputs(inner[0], needed)  # pjit, shard_map, custom_jvp_call, custom_vjp_call, remat
    return [True] * len(eqn.invars)
