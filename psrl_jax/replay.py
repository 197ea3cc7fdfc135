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
    its episode)."""

    frames: jax.Array
    first: jax.Array
    data: dict
    pos: jax.Array
    full: jax.Array
    last_done: jax.Array


class Sample(NamedTuple):
    """Transitions t and t + 1 of the same env: dicts of [B, ...] with "obs" and every field added."""

    first: dict
    second: dict


class Replay(NamedTuple):
    init: Callable  # (example transition, one env's fields, no batch axis) -> ReplayState
    add: Callable  # (state, transition with fields [E, ...]) -> ReplayState
    sample: Callable  # (state, key) -> Sample of batch_size transitions


def make_replay(capacity: int, num_envs: int, batch_size: int, frame_stack: int | None) -> Replay:
    """A buffer of `capacity` transitions (per agent) filled by `num_envs` envs at a time.

    frame_stack: L when "obs" is a uint8[L, H, W] frame stack (stored as frames), None to store
    obs as it is. Each transition added must have "obs", "terminated" and "truncated"; its obs is
    the one the step acted on, so obs of transition t + 1 is the next observation of t.
    """
    E = num_envs
    C = capacity // num_envs
    L = frame_stack or 1
    if C < L + 1:
        raise ValueError(f"capacity {capacity} holds {C} steps of {num_envs} envs; it needs at least {L + 1}")
    stacked = frame_stack is not None

    def fields(transition: dict) -> dict:
        """What goes to `data`: every field but a frame stack, which goes to `frames`."""
        return {k: v for k, v in transition.items() if not (stacked and k == "obs")}

    def init(example: dict) -> ReplayState:
        data = jax.tree.map(lambda v: jnp.zeros((C, E, *jnp.shape(v)), jnp.result_type(v)), fields(example))
        frames = jnp.zeros((C, E, *jnp.shape(example["obs"])[1:]), jnp.uint8) if stacked else None
        first = jnp.zeros((C, E), bool) if stacked else None
        return ReplayState(frames=frames, first=first, data=data, pos=jnp.int32(0), full=jnp.bool_(False),
                           last_done=jnp.ones((E,), bool))  # the first obs added began its episode

    def add(state: ReplayState, transition: dict) -> ReplayState:
        chex.assert_shape(transition["terminated"], (E,))
        frames, first = state.frames, state.first
        if stacked:
            frames = frames.at[state.pos].set(transition["obs"][:, -1])
            first = first.at[state.pos].set(state.last_done)
        data = jax.tree.map(lambda d, v: d.at[state.pos].set(v), state.data, fields(transition))
        nxt = state.pos + 1
        return ReplayState(frames=frames, first=first, data=data,
                           pos=nxt % C, full=state.full | (nxt == C),
                           last_done=transition["terminated"] | transition["truncated"])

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
        return Sample(first, second)

    return Replay(init, add, sample)
