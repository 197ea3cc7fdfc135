"""A replay buffer that stores each pixel observation as one frame and hands out frame stacks.

A frame stack uint8[L, H, W] shares L - 1 frames with the stack before it, so storing stacks
costs L times the memory of storing frames (for 50k transitions of 4 x 64 x 64: 800 MB against
200 MB per agent). Here each transition keeps only its observation's newest frame and a flag
`first` (the observation began an episode, so all its slots hold that frame, as
`envs.base.PixelEnv` makes them); `sample` rebuilds the stacks of o_t and o_{t+1} from frames
t - L + 1 .. t + 1, repeating an episode's first frame where a stack reaches back before it.

Pure functions over a NamedTuple state, in the style of flashbax: `make_replay(...)` returns
`Replay(init, add, sample)`. Each of E envs writes one transition per vector step into its
column of a circular time axis of C = capacity // E slots; `sample` draws uniformly among the
transitions whose stack and successor are both in the buffer.

With `keep_terminal` = R > 0 the buffer also keeps its R newest terminal transitions (o_t
whole, as a stack) in a second, circular store that the time axis does not overwrite, and
samples uniformly over the union of both stores. An agent that has stopped failing keeps
replaying how it failed: without them DDQN's targets on CartPole all approach 1 / (1 - gamma),
the actions' values merge, and a policy that held 500 falls back (docs/results.md).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp


class ReplayState(NamedTuple):
    """frames uint8[C, E, H, W] (newest frame of each stored obs) and first bool[C, E] (that
    obs began an episode), both None when obs are not frame stacks; data {field: [C, E, ...]}
    (the other fields, and obs itself when it is not a frame stack); pos int32[] (next slot);
    full bool[] (the axis has wrapped); last_done bool[E] (the last transition added ended
    its episode); kept {field: [R, ...]} (terminal transitions, "obs" whole), kept_added int32[]
    (terminal transitions ever added; the next goes to slot kept_added % R); kept is {} when R = 0."""

    frames: jax.Array
    first: jax.Array
    data: dict
    pos: jax.Array
    full: jax.Array
    last_done: jax.Array
    kept: dict
    kept_added: jax.Array


class Sample(NamedTuple):
    """Transitions t and t + 1 of the same env: dicts of [B, ...] with "obs" and every field added."""

    first: dict
    second: dict


class Replay(NamedTuple):
    init: Callable  # (example transition, one env's fields, no batch axis) -> ReplayState
    add: Callable  # (state, transition with fields [E, ...]) -> ReplayState
    sample: Callable  # (state, key) -> Sample of batch_size transitions


def make_replay(capacity: int, num_envs: int, batch_size: int, frame_stack: int | None,
                keep_terminal: int = 0) -> Replay:
    """A buffer of `capacity` transitions (per agent) filled by `num_envs` envs at a time.

    frame_stack: L when "obs" is a uint8[L, H, W] frame stack (stored as frames), None to store
    obs as it is. Each transition added must have "obs", "terminated" and "truncated"; its obs is
    the one the step acted on, so obs of transition t + 1 is the next observation of t.
    keep_terminal: R, terminal transitions kept apart (module docstring); at least num_envs, or 0.
    A kept transition is sampled with itself as its successor: its target must not bootstrap.
    """
    E = num_envs
    C = capacity // num_envs
    L = frame_stack or 1
    R = keep_terminal
    if C < L + 1:
        raise ValueError(f"capacity {capacity} holds {C} steps of {num_envs} envs; it needs at least {L + 1}")
    if 0 < R < E:
        raise ValueError(f"keep_terminal {R} is below num_envs {E}: one vector step may end {E} episodes")
    stacked = frame_stack is not None

    def fields(transition: dict) -> dict:
        """What goes to `data`: every field but a frame stack, which goes to `frames`."""
        return {k: v for k, v in transition.items() if not (stacked and k == "obs")}

    def init(example: dict) -> ReplayState:
        data = jax.tree.map(lambda v: jnp.zeros((C, E, *jnp.shape(v)), jnp.result_type(v)), fields(example))
        frames = jnp.zeros((C, E, *jnp.shape(example["obs"])[1:]), jnp.uint8) if stacked else None
        first = jnp.zeros((C, E), bool) if stacked else None
        kept = jax.tree.map(lambda v: jnp.zeros((R, *jnp.shape(v)), jnp.result_type(v)), example) if R else {}
        return ReplayState(frames=frames, first=first, data=data, pos=jnp.int32(0), full=jnp.bool_(False),
                           last_done=jnp.ones((E,), bool),  # the first obs added began its episode
                           kept=kept, kept_added=jnp.int32(0))

    def keep(state: ReplayState, transition: dict) -> tuple[dict, jax.Array]:
        """Write the transition's terminal rows to the next slots of `kept` (the others are dropped)."""
        if not R:
            return state.kept, state.kept_added
        term = transition["terminated"]
        rank = jnp.cumsum(term) - 1  # this step's terminal rows, in order
        slot = jnp.where(term, (state.kept_added + rank) % R, R)  # R: out of range, dropped
        kept = jax.tree.map(lambda d, v: d.at[slot].set(v, mode="drop"), state.kept, transition)
        return kept, state.kept_added + jnp.sum(term, dtype=jnp.int32)

    def add(state: ReplayState, transition: dict) -> ReplayState:
        chex.assert_shape(transition["terminated"], (E,))
        frames, first = state.frames, state.first
        if stacked:
            frames = frames.at[state.pos].set(transition["obs"][:, -1])
            first = first.at[state.pos].set(state.last_done)
        data = jax.tree.map(lambda d, v: d.at[state.pos].set(v), state.data, fields(transition))
        nxt = state.pos + 1
        kept, kept_added = keep(state, transition)
        return ReplayState(frames=frames, first=first, data=data,
                           pos=nxt % C, full=state.full | (nxt == C),
                           last_done=transition["terminated"] | transition["truncated"],
                           kept=kept, kept_added=kept_added)

    def stacks(state: ReplayState, t, e):
        """Frame stacks of transitions t and t + 1 (int32[B] each, env e): two uint8[B, L, H, W]."""
        # newest first: window[d] is the frame of t + 1 - d, for d = 0 .. L
        idx = (t[None] + 1 - jnp.arange(L + 1)[:, None]) % C
        window, began = state.frames[idx, e[None]], state.first[idx, e[None]]

        def stack_at(d0):  # the stack whose newest frame is window[d0]
            slots, frame, reset = [], window[d0], began[d0]
            for d in range(d0, d0 + L):  # L is static and small
                frame = jnp.where(reset[:, None, None], frame, window[d])
                reset = reset | began[d]
                slots.append(frame)
            return jnp.stack(slots[::-1], axis=1)

        return stack_at(1), stack_at(0)

    def sample(state: ReplayState, key: chex.PRNGKey) -> Sample:
        # Valid t: t + 1 written, and t's L - 1 predecessors not overwritten (when wrapped, the
        # L - 1 oldest slots lost theirs). Unwrapped, slot 0 began an episode, so nothing is lost.
        count = jnp.where(state.full, C - L, jnp.maximum(state.pos - 1, 1))
        start = jnp.where(state.full, state.pos + L - 1, 0)
        k_t, k_e = jax.random.split(key)
        t = (start + jax.random.randint(k_t, (batch_size,), 0, count)) % C
        e = jax.random.randint(k_e, (batch_size,), 0, E)
        first = jax.tree.map(lambda d: d[t, e], state.data)
        second = jax.tree.map(lambda d: d[(t + 1) % C, e], state.data)
        if stacked:
            first["obs"], second["obs"] = stacks(state, t, e)
        if R:  # each row from `kept` with its share of the union: kept / (kept + count * E)
            k_kept, k_which = jax.random.split(jax.random.fold_in(key, 1))  # R = 0 draws as before
            held = jnp.minimum(state.kept_added, R)
            j = jax.random.randint(k_kept, (batch_size,), 0, jnp.maximum(held, 1))
            from_kept = jax.random.uniform(k_which, (batch_size,)) * (held + count * E) < held
            taken = jax.tree.map(lambda k: k[j], state.kept)  # a kept row is its own successor: one gather for both
            pick = lambda k, v: jnp.where(from_kept.reshape(-1, *[1] * (v.ndim - 1)), k, v)
            first = jax.tree.map(pick, taken, first)
            second = jax.tree.map(pick, taken, second)
        return Sample(first, second)

    return Replay(init, add, sample)
