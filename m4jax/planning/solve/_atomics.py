"""A relaxed atomic min of non-negative float32 keys for the Triton kernels of :mod:`.tile_kernel`.

Why: Pallas' ``atomic_min`` on floats is two integer atomics (one for values >= 0, one for values < 0), each with
acquire-release semantics. In SASS every one of them is ``MEMBAR.ALL.GPU`` + ``ATOMG`` + ``CCTL.IVALL``: the
last invalidates the whole L1 of the SM, under the feet of the other programs there, and each atomic waits for
the one before. The pending keys need none of that: they are min-combined by all programs of a launch and read
only by the next launch, and they are never negative (costs >= +0), so their bit patterns order like int32.
This is one relaxed ``atom.min.s32`` per key.

It uses Pallas' private lowering helpers (JAX 0.10-0.11); where they are missing, :func:`atomic_min_keys` falls
back to ``plgpu.atomic_min`` (same values, the slower code).
"""

from __future__ import annotations

from functools import partial

from jax.experimental.pallas import triton as plgpu

try:
    from jax._src import core as jax_core
    from jax._src import state, tree_util
    from jax._src.lib.triton import dialect as tt_dialect
    from jax._src.pallas.triton import lowering
    from jax._src.pallas.triton import primitives as tp
    from jax._src.state import discharge as state_discharge
    from jax._src.state import indexing
    from jax._src.state import primitives as state_primitives

    _relaxed_min_p = jax_core.Primitive("m4jax_relaxed_atomic_min")

    @_relaxed_min_p.def_effectful_abstract_eval
    def _abstract_eval(*avals_flat, args_tree):
        return tp._atomic_abstract_eval(*avals_flat, args_tree=args_tree, atomic_type=tp.AtomicOpType.MIN)

    # The interpreter (tests on the CPU): a plain min, as for Pallas' own atomic_min.
    state_discharge.register_discharge_rule(_relaxed_min_p)(
        partial(tp._atomic_rmw_discharge_rule, atomic_type=tp.AtomicOpType.MIN))

    @lowering.register_lowering(_relaxed_min_p)
    def _lowering(ctx, *args_flat, args_tree):
        block_info, *_ = ctx.block_infos
        ptr, indexers, val, mask = args_tree.unflatten(args_flat)
        *_, value_aval, _ = args_tree.unflatten(ctx.avals_in)
        indexers = list(indexers)
        if not indexers or not isinstance(indexers[-1], indexing.NDIndexer):
            ref_aval = state.transform_type(indexers, ctx.avals_in[0])
            indexers.append(indexing.NDIndexer.make_trivial_indexer(ref_aval.shape))
        if len(indexers) != 1 or mask is not None:
            raise NotImplementedError("one indexer, no mask")
        ptr = lowering._compute_pointers_from_indices(ptr, block_info, indexers[0])
        val = lowering._ensure_ir_value(val, value_aval)
        bits = lowering._atomic_rmw(tt_dialect.RMWOp.MIN, tt_dialect.bitcast(lowering._fp_bits_type(ptr.type), ptr),
                                    tt_dialect.bitcast(lowering._fp_bits_type(val.type), val),
                                    semantic=tt_dialect.MemSemantic.RELAXED)
        return tt_dialect.bitcast(val.type, bits)

    def _relaxed_min(ref, idx, val):
        ref, transforms = state_primitives.get_ref_and_transforms(ref, idx, "atomic_rmw")
        args_flat, args_tree = tree_util.tree_flatten((ref, transforms, val, None))
        return _relaxed_min_p.bind(*args_flat, args_tree=args_tree)

    HAVE_RELAXED = True
except (ImportError, AttributeError):  # another JAX: Pallas' own atomic
    HAVE_RELAXED = False


def atomic_min_keys(ref, idx, val, relaxed: bool = True):
    """``ref[idx] = min(ref[idx], val)`` atomically for float32 ``val >= +0`` (inf allowed; not -0.0 or NaN), in
    a Pallas GPU kernel: ``ref`` a float32 ref such as ``(n + 1,)``, ``idx`` and ``val`` of equal shapes."""
    if relaxed and HAVE_RELAXED:
        return _relaxed_min(ref, idx, val)
    return plgpu.atomic_min(ref, idx, val)
