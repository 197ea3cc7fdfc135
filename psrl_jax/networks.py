"""Flax networks: a CNN encoder of uint8 frame stacks, the PSRL bottleneck, and the heads.

    obs --Encoder--> f --Dense--> g (n: the predicted state, in units of s / state_scale)
                       \\-Dense--> h (k_max latent features, masked to the first k)
    heads read z = [g, h] (psrl, e2e-bottleneck, repr-first), z = f (e2e, adqn, appo),
    z = s / state_scale (true-state), or z = [s / state_scale, h] while policy-first pretrains;
    the asymmetric critics (adqn, appo) read [z, s / state_scale].

`k` is an argument, not a module attribute, so it can be a traced value: PSRL-0 ... PSRL-k_max
share one set of shapes and one compiled program. Every network takes the true state `s`
(f32[..., n], raw units) as well; only the methods that use it read it.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.methods import Method


def _init(scale: float):
    """Weights of std scale / sqrt(fan_in), like orthogonal(scale) in size. Not orthogonal
    itself: jaxlib's batched QR, which it needs under vmap, deadlocks on a 2-thread CPU."""
    return nn.initializers.variance_scaling(scale * scale, "fan_in", "normal")


def _dense(features: int, scale: float = np.sqrt(2), dtype=None) -> nn.Dense:
    return nn.Dense(features, dtype=dtype, kernel_init=_init(scale), bias_init=nn.initializers.zeros)


def space_to_depth(x, kernel, stride: int):
    """The same VALID convolution with stride 1: x f32[B, H, W, C] -> f32[B, H/s, W/s, s*s*C]
    (cropped to the rows and columns the output reads), kernel f32[k, k, C, F] -> f32[k/s, k/s, s*s*C, F].
    Needs k % s == 0. Each s x s block of pixels becomes one pixel of s*s*C channels."""
    k, C, F = kernel.shape[0], kernel.shape[2], kernel.shape[3]
    q = k // stride
    oh, ow = (x.shape[-3] - k) // stride + 1, (x.shape[-2] - k) // stride + 1
    h, w = stride * (oh - 1 + q), stride * (ow - 1 + q)
    x = x[..., :h, :w, :].reshape(*x.shape[:-3], h // stride, stride, w // stride, stride, C)
    x = jnp.swapaxes(x, -4, -3).reshape(*x.shape[:-5], h // stride, w // stride, stride * stride * C)
    kernel = kernel.reshape(q, stride, q, stride, C, F).transpose(0, 2, 1, 3, 4, 5)
    return x, kernel.reshape(q, q, stride * stride * C, F)


def im2col_conv(x, kernel, stride: int):
    """VALID convolution as matrix products and slices, no convolution op.

    x f32[B, H, W, C], kernel f32[k, k, C, F] -> f32[B, H', W', F], equal to
    `lax.conv_general_dilated`. Why: XLA's CPU backend runs convolution gradients inside a
    `while` loop (our training scan) about ten times slower, and on the GPU under vmap over
    agents XLA's convolution is a grouped one, slower than a batched matmul (docs/performance.md).
    Where the stride divides the kernel, space-to-depth first makes the stride 1. Then of
    two equal forms the one that moves fewer bytes: im2col (k^2 slices of x side by side,
    times the kernel: oh*ow*k^2*C values) or shift-add (x times the kernel's k^2 taps at every
    pixel, then the taps' shifted outputs summed: H*W*k^2*F values). The first layer of a
    Nature CNN writes 43% fewer values by shift-add; its last layer fewer by im2col.
    """
    if stride > 1 and kernel.shape[0] % stride == 0:
        x, kernel = space_to_depth(x, kernel, stride)
        stride = 1
    k, C, F = kernel.shape[0], kernel.shape[2], kernel.shape[3]
    H, W = x.shape[-3], x.shape[-2]
    oh, ow = (H - k) // stride + 1, (W - k) // stride + 1
    if stride == 1 and H * W * F < oh * ow * C:
        taps = x @ kernel.transpose(2, 0, 1, 3).reshape(C, k * k * F)  # [B, H, W, k*k*F]
        taps = taps.reshape(*taps.shape[:-1], k, k, F)
        return sum(taps[..., i: i + oh, j: j + ow, i, j, :] for i in range(k) for j in range(k))
    cols = [x[..., i: i + stride * (oh - 1) + 1: stride, j: j + stride * (ow - 1) + 1: stride, :]
            for i in range(k) for j in range(k)]
    return jnp.concatenate(cols, axis=-1) @ kernel.reshape(-1, F)


class Conv(nn.Module):
    """A VALID, strided 2-D convolution of NHWC inputs; kernel [k, k, C, F] and bias [F]."""

    features: int
    kernel_size: int
    stride: int
    # "im2col" or "xla". Under vmap over agents' weights XLA's convolution becomes a grouped
    # one, im2col a batched matmul: faster for DDQN agents under vmap (docs/performance.md).
    impl: str = "im2col"
    dtype: str = "float32"  # compute dtype; the parameters stay float32

    @nn.compact
    def __call__(self, x):
        kernel = self.param("kernel", _init(np.sqrt(2)),
                            (self.kernel_size, self.kernel_size, x.shape[-1], self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        x, kernel, bias = (v.astype(self.dtype) for v in (x, kernel, bias))
        if self.impl == "im2col":
            y = im2col_conv(x, kernel, self.stride)
        else:
            y = jax.lax.conv_general_dilated(x, kernel, (self.stride,) * 2, "VALID",
                                             dimension_numbers=("NHWC", "HWIO", "NHWC"))
        return y + bias


class Encoder(nn.Module):
    """uint8[..., L, H, W] frame stack -> float32[..., hidden] features (Nature-style CNN).

    dtype "bfloat16" runs the convolutions and the dense layer in bfloat16 (tensor cores) on
    float32 parameters; the features come out float32. conv_impl is `Conv.impl`.
    """

    conv: Sequence[tuple[int, int, int]]
    hidden: int
    dtype: str = "float32"
    conv_impl: str = "im2col"

    @nn.compact
    def __call__(self, frames):
        x = jnp.moveaxis(frames, -3, -1).astype(self.dtype) / 255.0  # frames become channels
        batch = x.shape[:-3]
        x = x.reshape(-1, *x.shape[-3:])
        for channels, kernel, stride in self.conv:
            x = nn.relu(Conv(channels, kernel, stride, self.conv_impl, self.dtype)(x))
        x = x.reshape(*batch, -1)
        return nn.relu(_dense(self.hidden, dtype=self.dtype)(x)).astype(jnp.float32)


class Torso(nn.Module):
    """obs -> (z, g, h): the heads' input, the state prediction f32[n] and the latent f32[k_max]."""

    method: Method
    state_size: int
    k_max: int
    conv: Sequence[tuple[int, int, int]]
    hidden: int
    state_scale: Sequence[float]
    cnn_dtype: str = "float32"
    conv_impl: str = "im2col"

    @classmethod
    def from_config(cls, config, method: Method, state_size: int) -> "Torso":
        """The torso a trainer's config describes (its network keys; state_scale defaults to 1)."""
        return cls(method, state_size, config.k_max, config.conv, config.hidden,
                   config.scale_for(state_size), config.cnn_dtype, config.conv_impl)

    def scaled(self, s):
        """s f32[..., n] in raw units -> s / state_scale, the units of g."""
        return s / jnp.asarray(self.state_scale, jnp.float32)

    def with_state(self, z, s):
        """[z, s / state_scale]: the input of the asymmetric critics (adqn, appo)."""
        return jnp.concatenate([z, self.scaled(s)], axis=-1)

    @nn.compact
    def __call__(self, obs, k, s=None, state_input=False):
        """state_input (bool, may be traced): read s in place of g(o) (policy-first pretraining)."""
        batch = obs.shape[:-3] if self.method.pixels else obs.shape[:-1]
        zeros_h = jnp.zeros((*batch, self.k_max))
        if not self.method.pixels:  # the true-state baseline: the same heads on s
            g = self.scaled(obs)
            return g, g, zeros_h
        f = Encoder(self.conv, self.hidden, self.cnn_dtype, self.conv_impl)(obs)
        if not self.method.bottleneck:
            return f, jnp.zeros((*batch, self.state_size)), zeros_h
        g = _dense(self.state_size, 1.0)(f)
        h = _dense(self.k_max, 1.0)(f) * (jnp.arange(self.k_max) < k)
        if self.method.pretrain == "policy":
            return jnp.concatenate([jnp.where(state_input, self.scaled(s), g), h], axis=-1), g, h
        return jnp.concatenate([g, h], axis=-1), g, h


def _mlp(x, hidden: int, out: int, out_scale: float, activation):
    for _ in range(2):
        x = activation(_dense(hidden)(x))
    return _dense(out, out_scale)(x)


class QNetwork(nn.Module):
    """obs, k, s -> {"q": f32[..., A], "state": g, "latent": h}, and for adqn "critic_q":
    f32[..., A], the asymmetric critic Q(o, s, .) on the same torso."""

    torso: Torso
    num_actions: int

    @nn.compact
    def __call__(self, obs, k, s=None, state_input=False):
        z, g, h = self.torso(obs, k, s, state_input)
        out = {"q": _mlp(z, self.torso.hidden, self.num_actions, 1.0, nn.relu), "state": g, "latent": h}
        if self.torso.method.asymmetric:
            out["critic_q"] = _mlp(self.torso.with_state(z, s), self.torso.hidden, self.num_actions, 1.0, nn.relu)
        return out


class ActorCritic(nn.Module):
    """obs, k, s -> {"actor": logits f32[..., A] or Gaussian mean f32[..., A], "log_std": f32[A],
    "value": f32[...], "state": g, "latent": h}. Actor and critic share the torso; for appo
    the critic reads s as well, V(o, s)."""

    torso: Torso
    action_dim: int

    @nn.compact
    def __call__(self, obs, k, s=None, state_input=False):
        z, g, h = self.torso(obs, k, s, state_input)
        actor = _mlp(z, self.torso.hidden, self.action_dim, 0.01, nn.tanh)
        zv = self.torso.with_state(z, s) if self.torso.method.asymmetric else z
        value = _mlp(zv, self.torso.hidden, 1, 1.0, nn.tanh)[..., 0]
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        return {"actor": actor, "log_std": log_std, "value": value, "state": g, "latent": h}


def keep_frozen(new, old, freeze_torso, freeze_heads):
    """Parameters after an update with the frozen parts put back: the torso (CNN, g and h) where
    freeze_torso, everything else (the heads) where freeze_heads; both bool[], may be traced.
    Masking the update, not the gradient, because Adam moves parameters on zero gradients."""

    def pick(path, n, o):
        frozen = freeze_torso if any(getattr(p, "key", None) == "torso" for p in path) else freeze_heads
        return jnp.where(frozen, o, n)

    return jax.tree_util.tree_map_with_path(pick, new, old)
