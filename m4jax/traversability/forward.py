"""Pure forward pass of a traversability net: heights in metres -> per-cell hazard, and the patch readout.

Every function here is pure and jit-able, and takes the flat parameter dict (:func:`m4jax.traversability.config.param_shapes`)
and a :class:`~m4jax.traversability.config.NetConfig`; score = ``exp(-hazard)`` in (0, 1].

Offset invariance: every first-layer kernel is projected to zero sum (``K - mean(K)``), so a constant added
to the heights cancels exactly; the mean height is subtracted first only to keep float32 precise.

Output semantics (docs/traversability.md): the per-cell score answers "can the robot's body be on this
cell, driving along the heading". The MJX labels are per *start pose*; training reduces the per-cell hazard
to a patch hazard with a learned soft-max over the robot's swept footprint (:func:`patch_hazard`), so the
per-cell map stays local and the planner's footprint inflation plays the role of that reduction.

Headings: the nets are trained with travel along +x. Heading ``k`` of the planner's 8 moves
(``m4jax.planning`` ``DIRS``, counter-clockwise from +x in 45 degree steps) is the same net with every 3x3
kernel rotated by ``k * 45`` degrees (its ring of 8 taps shifted by ``k``): exact for the 4 axis headings,
an approximation for the diagonals. The orientation-free map is the maximum hazard over the 4 axis headings.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from m4jax.traversability.config import NetConfig

# The 8 taps of a 3x3 kernel around its centre, counter-clockwise from +x (kernel rows are y, cols are x).
_RING = ((1, 2), (2, 2), (2, 1), (2, 0), (1, 0), (0, 0), (0, 1), (0, 2))


def _rotate_kernel(k: jax.Array, heading: int) -> jax.Array:
    """Rotate a ``(3, 3, I, O)`` kernel by ``heading * 45`` degrees counter-clockwise (ring shift)."""
    heading %= 8
    if heading == 0:
        return k
    out = k
    for i, (r, c) in enumerate(_RING):
        r2, c2 = _RING[(i + heading) % 8]
        out = out.at[r2, c2].set(k[r, c])
    return out


def _conv(x: jax.Array, k: jax.Array, d: int, groups: int = 1) -> jax.Array:
    """'SAME' 3x3 correlation with dilation ``d`` and edge-replicated borders. x: (B, H, W, C)."""
    xp = jnp.pad(x, ((0, 0), (d, d), (d, d), (0, 0)), mode="edge")
    return jax.lax.conv_general_dilated(
        xp, k, (1, 1), "VALID", rhs_dilation=(d, d), dimension_numbers=("NHWC", "HWIO", "NHWC"),
        feature_group_count=groups, precision=jax.lax.Precision.HIGHEST,
    )


def _conv1(x: jax.Array, k: jax.Array, d: int) -> jax.Array:
    """:func:`_conv` for one input channel as 9 shifted multiply-adds: XLA fuses them into one loop, where a
    1-channel convolution is poorly served by the convolution kernels (3-10x slower on CPU)."""
    b, h, w, _ = x.shape
    xp = jnp.pad(x, ((0, 0), (d, d), (d, d), (0, 0)), mode="edge")
    out = 0.0
    for i in range(3):
        for j in range(3):
            out = out + xp[:, i * d : i * d + h, j * d : j * d + w, :] * k[i, j, 0]
    return out


def _stack_headings(k: jax.Array, headings: tuple[int, ...]) -> jax.Array:
    """``(3, 3, I, O)`` -> ``(3, 3, I, K*O)``: the kernel rotated to each heading, stacked on the out axis."""
    return jnp.concatenate([_rotate_kernel(k, h) for h in headings], axis=-1)


def _shallow_hazard(params, config, x, kernels, headings, reduce_max=False):
    """W&H net written as scalar-weighted shifted sums over ``(B, H, W)`` planes: one fused loop per map
    (no channel axis in memory), ~20x faster on CPU than convolution + matmul and as fast on GPU."""
    b, hh, ww = x.shape
    r = max(config.dilations)
    xp = jnp.pad(x, ((0, 0), (r, r), (r, r)), mode="edge")
    shifted = {(d, i, j): xp[:, r + (i - 1) * d : r + (i - 1) * d + hh, r + (j - 1) * d : r + (j - 1) * d + ww]
               for d in config.dilations for i in range(3) for j in range(3)}
    w = jax.nn.softplus(params["head_raw"])  # (D*C, modes), positive
    out = []
    for hd in headings:
        per_mode = [0.0] * w.shape[1]
        for di, d in enumerate(config.dilations):
            k = _rotate_kernel(kernels[d], hd)[:, :, 0, :]  # (3, 3, C)
            for c in range(k.shape[-1]):
                acc = sum(shifted[(d, i, j)] * k[i, j, c] for i in range(3) for j in range(3))
                a = jnp.abs(acc)
                for m in range(w.shape[1]):
                    per_mode[m] = per_mode[m] + w[di * k.shape[-1] + c, m] * a
        if reduce_max:  # elementwise max over headings, heading by heading: stays one fused loop
            out = [tuple(per_mode) if not out else tuple(jnp.maximum(a, b) for a, b in zip(out[0], per_mode))]
        else:
            out.append(tuple(per_mode))
    return jnp.stack([jnp.stack(pm, axis=-1) for pm in out], axis=3)  # (B, H, W, K or 1, modes)


def hazard(params: dict, config: NetConfig, height: jax.Array, headings: tuple[int, ...] = (0,),
           reduce_max: bool = False) -> jax.Array:
    """Per-cell hazard ``(B, H, W, K, modes) >= 0`` of heights ``(B, H, W)`` in metres, one slice per heading
    in ``headings`` (0..7, multiples of 45 degrees counter-clockwise from +x); score = ``exp(-hazard)``.

    Pure and jit-able. All headings run in one pass: each 3x3 kernel is rotated per heading and the copies
    are stacked as extra channels (grouped convolutions in the deep net). ``reduce_max``: return only the
    maximum over the headings, ``(B, H, W, 1, modes)`` (the orientation-free map).
    """
    if config.arch == "deep" and len(headings) > 1 and all(h % 2 == 0 for h in headings):
        # Axis headings of the deep net: run the +x net on the map turned by quarter turns (exactly the same
        # function as rotated kernels, see the tests) -- 3x faster on CPU than grouped convolutions.
        outs = []
        for hd in headings:
            xr = height
            for _ in range(hd // 2):  # frame whose +x is heading hd: a'[i, j] = a[j, W-1-i]
                xr = jnp.swapaxes(xr[:, :, ::-1], 1, 2)
            o = hazard(params, config, xr, (0,))
            for _ in range(hd // 2):  # and back: out[r, c] = out'[W-1-c, r]
                o = jnp.swapaxes(o, 1, 2)[:, :, ::-1]
            outs.append(o)
        out = jnp.concatenate(outs, axis=3)
        return jnp.max(out, axis=3, keepdims=True) if reduce_max else out
    nk = len(headings)
    b, hh, ww = height.shape
    x = (height - jnp.mean(height, axis=(1, 2), keepdims=True)) * config.height_scale
    kernels = {}
    for d in config.dilations:
        k = params[f"conv_d{d}"]
        kernels[d] = k - jnp.mean(k, axis=(0, 1), keepdims=True)  # zero-sum: blind to a constant height offset
    if config.arch == "shallow":
        return _shallow_hazard(params, config, x, kernels, headings, reduce_max)
    feats = [_conv1(x[..., None], _stack_headings(kernels[d], headings), d).reshape(b, hh, ww, nk, -1)
             for d in config.dilations]
    f = jnp.concatenate(feats, axis=-1)  # (B, H, W, K, D*C)
    f = jax.nn.relu(f + params["bias0"])
    for i, d in enumerate(config.hidden_dilations):
        flat = f.reshape(b, hh, ww, -1)  # heading-major channels, one group per heading
        f = _conv(flat, _stack_headings(params[f"hidden{i}"], headings), d, groups=nk).reshape(b, hh, ww, nk, -1)
        f = jax.nn.relu(f + params[f"hidden{i}_bias"])
    out = jax.nn.softplus(f @ params["head"] + params["head_bias"])
    return jnp.max(out, axis=3, keepdims=True) if reduce_max else out


def patch_hazard(params: dict, config: NetConfig, cell_hazard: jax.Array) -> jax.Array:
    """Reduce per-cell hazard ``(B, P, P, modes)`` of patches to one hazard per start pose ``(B, modes)``.

    A soft maximum (softmax-weighted mean, temperature ``readout_temperature``) of ``mask * hazard`` where
    ``mask = sigmoid(readout)`` is a learned weight per patch cell, initialised to the robot's footprint
    swept along +x. ``exp(-patch_hazard)`` is the probability that the start pose is traversable; it is at
    most the worst masked cell's score, so per-cell scores are calibrated against the labels.
    """
    cell_hazard = cell_hazard[:, :, :, 0] if cell_hazard.ndim == 5 else cell_hazard
    b, p, q, m = cell_hazard.shape
    mask = jax.nn.sigmoid(params["readout"])
    if mask.shape[:2] != (p, q):
        raise ValueError(f"readout mask is {mask.shape[:2]} cells, patches are {(p, q)}")
    z = (cell_hazard * mask).reshape(b, p * q, m)
    w = jax.nn.softmax(z / config.readout_temperature, axis=1)
    return jnp.sum(w * z, axis=1)


def patch_logprob(params: dict, config: NetConfig, patches: jax.Array) -> jax.Array:
    """``(B, P, P)`` label patches -> ``log p(traversable)`` ``(B, modes)`` (``= -patch hazard``)."""
    return -patch_hazard(params, config, hazard(params, config, patches))

