"""Networks: the K mask, the methods' inputs, im2col against XLA's convolution, and where
the supervised gradient goes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax.traverse_util import flatten_dict

from psrl_jax import losses
from psrl_jax.methods import METHODS
from psrl_jax.networks import ActorCritic, QNetwork, Torso, im2col_conv, keep_frozen

CONV = ((8, 4, 2), (8, 3, 1))


def _torso(method="psrl", k_max=3):
    return Torso(METHODS[method], state_size=4, k_max=k_max, conv=CONV, hidden=16, state_scale=(1.0, 2.0, 0.5, 4.0))


def _frames(n=5, size=16, seed=0):
    return jax.random.randint(jax.random.key(seed), (n, 2, size, size), 0, 256).astype(jnp.uint8)


def test_im2col_equals_xla_convolution():
    x = jax.random.normal(jax.random.key(0), (3, 19, 17, 5))
    w = jax.random.normal(jax.random.key(1), (4, 4, 5, 6))
    w8 = jax.random.normal(jax.random.key(2), (8, 8, 5, 3))
    w1 = jax.random.normal(jax.random.key(3), (3, 3, 5, 2))
    # stride 2 and 4 divide the kernel (space-to-depth); 3 does not; sizes leave remainders
    forms = set()
    for w, stride in ((w, 1), (w, 2), (w, 3), (w8, 4), (w8, 2), (w1, 1)):
        ref = jax.lax.conv_general_dilated(x, w, (stride, stride), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC"))
        np.testing.assert_allclose(im2col_conv(x, w, stride), ref, rtol=1e-4, atol=1e-4)
        eqns = jax.make_jaxpr(lambda x, w: im2col_conv(x, w, stride))(x, w).eqns
        forms.add("im2col" if any(e.primitive.name == "concatenate" for e in eqns) else "shift-add")
    assert forms == {"im2col", "shift-add"}  # both forms were checked


def test_conv_impl_choices_give_one_network():
    obs = _frames()
    nets = {impl: QNetwork(_torso().clone(conv_impl=impl), 2) for impl in ("im2col", "xla")}
    params = nets["xla"].init(jax.random.key(0), obs, 1)
    assert jax.tree.structure(nets["im2col"].init(jax.random.key(0), obs, 1)) == jax.tree.structure(params)
    out = {impl: net.apply(params, obs, 1)["q"] for impl, net in nets.items()}
    np.testing.assert_allclose(out["im2col"], out["xla"], rtol=1e-4, atol=1e-5)


def test_bfloat16_encoder_keeps_float32_parameters_and_matches_the_float32_one():
    obs = _frames()
    f32, bf16 = QNetwork(_torso(), 2), QNetwork(_torso().clone(cnn_dtype="bfloat16"), 2)
    params = f32.init(jax.random.key(0), obs, 1)
    assert jax.tree.structure(bf16.init(jax.random.key(0), obs, 1)) == jax.tree.structure(params)  # same checkpoints
    ref, low = f32.apply(params, obs, 1), bf16.apply(params, obs, 1)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(params)) and low["q"].dtype == jnp.float32
    assert not np.array_equal(low["state"], ref["state"])  # the CNN really ran in bfloat16
    scale = np.abs(np.asarray(ref["state"])).max()
    np.testing.assert_allclose(low["state"], ref["state"], atol=0.05 * scale)  # 8 mantissa bits, 3 layers
    grads = jax.grad(lambda p: jnp.sum(bf16.apply(p, obs, 1)["q"]))(params)
    assert all(g.dtype == jnp.float32 for g in jax.tree.leaves(grads))


def test_latent_is_masked_to_the_first_k_with_k_traced():
    net = QNetwork(_torso(k_max=3), num_actions=2)
    obs = _frames()
    params = net.init(jax.random.key(0), obs, 0)
    latents = jax.jit(jax.vmap(lambda k: net.apply(params, obs, k)["latent"]))(jnp.arange(4))
    for k in range(4):
        assert np.all(np.asarray(latents[k][:, k:]) == 0.0)
        assert np.all(np.abs(np.asarray(latents[k][:, :k])) > 0.0)


def test_methods_feed_the_heads_what_they_should():
    obs = _frames()
    params = QNetwork(_torso("psrl"), 2).init(jax.random.key(0), obs, 1)
    z, g, h = _torso("psrl").apply({"params": params["params"]["torso"]}, obs, 1)
    assert z.shape == (5, 4 + 3) and np.allclose(z, np.concatenate([g, h], -1))
    e2e = _torso("e2e")
    z, g, _ = e2e.apply(e2e.init(jax.random.key(0), obs, 0), obs, 0)
    assert z.shape == (5, 16) and np.all(np.asarray(g) == 0.0)  # the encoder's features, no g
    s = jnp.array([[1.0, 2.0, 3.0, 4.0]])
    ts = _torso("true-state")
    z, g, _ = ts.apply(ts.init(jax.random.key(0), s, 0), s, 0)
    np.testing.assert_allclose(z, [[1.0, 1.0, 6.0, 1.0]])  # s / state_scale, no CNN


def test_actor_critic_outputs():
    net = ActorCritic(_torso(), action_dim=2)
    obs = _frames()
    out = net.apply(net.init(jax.random.key(0), obs, 0), obs, 0)
    assert out["actor"].shape == (5, 2) and out["value"].shape == (5,) and out["log_std"].shape == (2,)


@pytest.mark.parametrize("beta", [0.0, 2.0])
def test_supervision_reaches_g_only_when_beta_is_positive(beta):
    """grad(RL + beta * sup) - grad(RL) = beta * grad(sup): zero for beta = 0, and for beta > 0
    it reaches g and the encoder but neither the latent head nor the Q head."""
    net = QNetwork(_torso(k_max=3), num_actions=2)
    obs = _frames()
    params = net.init(jax.random.key(0), obs, 2)
    target_q = jax.random.normal(jax.random.key(1), (5, 2))
    s = jax.random.normal(jax.random.key(2), (5, 4))

    def total(p, beta):
        out = net.apply(p, obs, 2)
        rl = (jnp.mean((out["q"] - target_q) ** 2), {})
        return losses.psrl_loss(rl, losses.supervised_loss(out["state"], s), beta)[0]

    diff = jax.tree.map(lambda a, b: a - b, jax.grad(total)(params, beta), jax.grad(total)(params, 0.0))
    norms = {"/".join(k): float(jnp.abs(v).max()) for k, v in flatten_dict(diff["params"]).items()}
    g_head = [k for k in norms if k.startswith("torso/Dense_") and "Encoder" not in k]
    assert len(g_head) == 4  # g and h: kernel and bias each
    if beta == 0.0:
        assert max(norms.values()) == 0.0
    else:
        assert norms["torso/Dense_0/kernel"] > 0  # g
        assert norms["torso/Dense_1/kernel"] == 0  # h: not supervised
        assert any(v > 0 for k, v in norms.items() if "Encoder" in k)
        assert all(v == 0 for k, v in norms.items() if not k.startswith("torso/"))  # the Q head
    # The RL loss alone reaches g too: the paper trains g and pi jointly.
    rl_grad = jax.grad(total)(params, 0.0)["params"]["torso"]["Dense_0"]["kernel"]
    assert float(jnp.abs(rl_grad).max()) > 0


@pytest.mark.parametrize("net_cls,method,critic", [(QNetwork, "adqn", "critic_q"), (ActorCritic, "appo", "value")])
def test_asymmetric_critics_read_s_and_actors_do_not(net_cls, method, critic):
    net = net_cls(_torso(method), 2)
    obs = _frames()
    s = jax.random.normal(jax.random.key(1), (5, 4))
    params = net.init(jax.random.key(0), obs, 0, s)
    a, b = net.apply(params, obs, 0, s), net.apply(params, obs, 0, s + 1.0)
    actor = "q" if critic == "critic_q" else "actor"
    assert np.array_equal(a[actor], b[actor])
    assert np.all(np.abs(np.asarray(a[critic] - b[critic])) > 0)
    # The symmetric method's critic ignores s.
    sym = net_cls(_torso("e2e"), 2)
    p = sym.init(jax.random.key(0), obs, 0, s)
    assert np.array_equal(sym.apply(p, obs, 0, s)["q" if critic == "critic_q" else "value"],
                          sym.apply(p, obs, 0, s + 1.0)["q" if critic == "critic_q" else "value"])


def test_policy_first_heads_read_s_while_pretraining():
    net = QNetwork(_torso("policy-first"), 2)
    obs = _frames()
    s = jax.random.normal(jax.random.key(1), (5, 4))
    params = net.init(jax.random.key(0), obs, 0, s)
    on_s = jax.jit(lambda o, x, flag: net.apply(params, o, 0, x, flag)["q"])
    # Reading s: other frames give the same Q; reading g(o): other s gives the same Q.
    assert np.array_equal(on_s(obs, s, True), on_s(_frames(seed=3), s, True))
    assert np.array_equal(on_s(obs, s, False), on_s(obs, s + 1.0, False))
    assert not np.allclose(on_s(obs, s, True), on_s(obs, s, False))


def test_keep_frozen_puts_back_the_torso_or_the_heads():
    net = QNetwork(_torso(), 2)
    old = net.init(jax.random.key(0), _frames(), 0)
    new = jax.tree.map(lambda x: x + 1.0, old)
    for freeze_torso, freeze_heads in [(True, False), (False, True)]:
        kept = flatten_dict(keep_frozen(new, old, jnp.bool_(freeze_torso), jnp.bool_(freeze_heads))["params"])
        for path, value in kept.items():
            frozen = freeze_torso if path[0] == "torso" else freeze_heads
            expected = flatten_dict(old["params"] if frozen else new["params"])[path]
            assert np.array_equal(value, expected), path
