"""The frame replay buffer: the stacks it rebuilds equal the env's own frame stacks, across
episode boundaries and after the buffer wraps, and it samples exactly the transitions that
are whole (hand-computed set)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from psrl_jax import envs
from psrl_jax.replay import make_replay

E, L, C, N = 3, 3, 12, 40  # envs, frames per stack, slots per env, vector steps added


@functools.cache  # the tests read the same rollouts; none changes them
def _rollout(pixels: bool, steps: int = N):
    """`steps` vector steps of CartPole with random actions -> (transitions, one dict of [E, ...] per step; obs [steps + 1, E, ...])."""
    env = envs.make("cartpole", image_size=16, frame_stack=L, pixels=pixels)
    obs, state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), E))
    step = jax.jit(jax.vmap(env.step))
    out, all_obs = [], [obs]
    for n in range(steps):
        a = jax.random.randint(jax.random.key(100 + n), (E,), 0, 2)
        nxt, state, reward, term, trunc, _ = step(jax.random.split(jax.random.key(1000 + n), E), state, a)
        out.append({"obs": obs, "action": a, "reward": reward, "terminated": term, "truncated": trunc,
                    "id": n * E + jnp.arange(E)})  # which (step, env) a sampled transition is
        obs = nxt
        all_obs.append(obs)
    return out, np.stack(all_obs)


@pytest.mark.parametrize("pixels", [True, False])
def test_samples_are_the_env_transitions_and_only_the_whole_ones(pixels):
    transitions, obs = _rollout(pixels)
    buffer = make_replay(C * E, E, 512, L if pixels else None)
    state = buffer.init(jax.tree.map(lambda v: v[0], transitions[0]))
    add = jax.jit(buffer.add)
    for tr in transitions:
        state = add(state, tr)
    sample = jax.jit(buffer.sample)
    seen = set()
    for i in range(4):
        s = jax.device_get(sample(state, jax.random.key(i)))
        for b in range(512):
            n, e = divmod(int(s.first["id"][b]), E)
            seen.add(n)
            np.testing.assert_array_equal(s.first["obs"][b], obs[n, e])  # o_t as the env made it
            np.testing.assert_array_equal(s.second["obs"][b], obs[n + 1, e])  # and o_{t+1}
            assert int(s.second["id"][b]) == (n + 1) * E + e
            assert bool(s.first["terminated"][b]) == bool(transitions[n]["terminated"][e])
    # The buffer holds steps N - C .. N - 1; the newest has no successor yet, and with frame
    # stacks the L - 1 oldest lost the frames before them.
    lost = L - 1 if pixels else 0
    assert seen == set(range(N - C + lost, N - 1))
    if pixels:  # the window crossed episode boundaries, so the reset rule was exercised
        ended = np.stack([np.asarray(t["terminated"] | t["truncated"]) for t in transitions[N - C:]])
        assert ended.any()


def test_before_wrapping_every_written_transition_but_the_newest_is_sampled():
    transitions, obs = _rollout(True)
    buffer = make_replay(C * E, E, 512, L)
    state = buffer.init(jax.tree.map(lambda v: v[0], transitions[0]))
    for tr in transitions[:5]:
        state = buffer.add(state, tr)
    s = jax.device_get(buffer.sample(state, jax.random.key(0)))
    ids = s.first["id"]
    assert set((ids // E).tolist()) == {0, 1, 2, 3}
    for b in range(64):
        n, e = divmod(int(ids[b]), E)
        np.testing.assert_array_equal(s.first["obs"][b], obs[n, e])
        np.testing.assert_array_equal(s.second["obs"][b], obs[n + 1, e])


def test_a_frame_replay_uses_a_stack_fraction_of_the_memory():
    transitions, _ = _rollout(True)
    example = jax.tree.map(lambda v: v[0], transitions[0])
    state = jax.eval_shape(make_replay(C * E, E, 8, L).init, example)
    assert state.frames.shape == (C, E, 16, 16) and "obs" not in state.data
    with pytest.raises(ValueError, match="needs at least 4"):
        make_replay(3 * E, E, 8, L)


@pytest.mark.parametrize("pixels", [True, False])
def test_kept_terminal_transitions_outlive_the_buffer_and_are_sampled_at_their_share(pixels):
    steps, R = 2 * N, 4
    transitions, obs = _rollout(pixels, steps)
    buffer = make_replay(C * E, E, 512, L if pixels else None, keep_terminal=R)
    state = buffer.init(jax.tree.map(lambda v: v[0], transitions[0]))
    add = jax.jit(buffer.add)
    for tr in transitions:
        state = add(state, tr)
    terminal = [(n, e) for n in range(steps) for e in range(E) if transitions[n]["terminated"][e]]
    assert len(terminal) > R and terminal[-R][0] < steps - C  # R were overwritten; some kept ones left the time axis
    newest = {n * E + e for n, e in terminal[-R:]}
    kept_rows, rows, sample = 0, 0, jax.jit(buffer.sample)
    for i in range(4):
        s = jax.device_get(sample(state, jax.random.key(i)))
        ids, next_ids = s.first["id"], s.second["id"]
        kept = ids == next_ids  # a kept transition is its own successor; a stored one's is id + E
        assert np.all(kept | (next_ids == ids + E))
        assert {int(x) for x in ids[kept]} == newest
        for b in np.flatnonzero(kept):
            n, e = divmod(int(ids[b]), E)
            np.testing.assert_array_equal(s.first["obs"][b], obs[n, e])
            assert s.first["terminated"][b] and s.second["terminated"][b]
        kept_rows, rows = kept_rows + kept.sum(), rows + len(ids)
    whole = C - (L if pixels else 1)  # transitions per env that the time axis can sample (the first test's set)
    share = R / (R + whole * E)  # uniform over the union of both stores
    assert abs(kept_rows / rows - share) < 4 * np.sqrt(share * (1 - share) / rows)


def test_keep_terminal_below_num_envs_is_refused():
    with pytest.raises(ValueError, match="below num_envs"):
        make_replay(C * E, E, 8, L, keep_terminal=E - 1)
