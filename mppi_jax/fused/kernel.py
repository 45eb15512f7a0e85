"""The whole horizon of every sample in one Pallas kernel; small functions in one program.

:func:`batched_scan` turns a per-sample step ``step_fn(consts, carry, u_k, k, xs_k) ->
(carry, y_k)`` into ``rollouts(consts, carry0, u, xs) -> ys`` for ``N`` samples, as the plain
``vmap(lambda u: lax.scan(...))`` would, but as one ``pallas_call``: each program takes a
block of samples (one lane each), loads the shared values once, runs the ``T`` steps in a
loop with the whole state in registers, and writes each step's outputs. The step's body is
:func:`mppi_jax.fused.scalarize.evaluate` of ``step_fn``: the same pure JAX code the plain
path runs, one scalar per register vector.

Layout (all chosen for Triton, whose blocks must have power-of-two shapes):

- the shared values (``consts``, ``carry0``, ``xs``), read one scalar at a time: with
  :data:`PACK` the floats in one vector and the integers and booleans in another, each
  padded to a power of two; without it one kernel argument per leaf;
- ``u`` as ``(rows, N_pad)``: row ``k * nu + j`` holds control ``j`` of step ``k`` of every
  sample, rows padded to a power of two, samples to a multiple of the block;
- the outputs as one float array ``(rows, N_pad)``, row ``k * m + i`` for entry ``i`` of the
  flattened step output; booleans and integers are stored as floats (exact for 0/1 and
  small counts) and cast back.

:func:`call` runs a function of a few hundred scalars (a tick's plan, its prediction) as one
single-program kernel the same way.

``interpret=True`` runs the same kernel through Pallas's interpreter, on any backend: the
tests check it against the plain path on a CPU.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from mppi_jax.fused import scalarize as sc

__all__ = ["batched_scan", "call", "BLOCK"]

#: Samples per program (one lane each).
BLOCK = 128

#: Shared inputs and single-program outputs. ``True`` (default): packed into one float and one
#: int32 vector of power-of-two length (the layout Triton's block loads want; the layout
#: measured on a GPU). ``False``: one kernel argument per leaf, read and written a scalar at
#: a time, so that no packing runs before a kernel and no slicing after it (each is a kernel
#: or a copy of its own on a GPU); tested through the interpreter and lowered for CUDA, not
#: yet run on a GPU.
PACK = True


def _pow2(n: int) -> int:
    return 1 << max(0, (max(n, 1) - 1).bit_length())


def _is_float(dtype) -> bool:
    return jnp.issubdtype(dtype, jnp.floating)


class _Packer:
    """Places the shared leaves in a float vector and an int32 vector (static offsets)."""

    def __init__(self, fdtype):
        self.fdtype = fdtype
        self.fparts: list = []
        self.iparts: list = []
        self.nf = self.ni = 0

    def add(self, leaf) -> tuple[str, int, Any, tuple]:
        leaf = jnp.asarray(leaf)
        flat = leaf.reshape(-1)
        if _is_float(leaf.dtype):
            off, self.nf = self.nf, self.nf + flat.size
            self.fparts.append(flat.astype(self.fdtype))
            return ("f", off, leaf.dtype, leaf.shape)
        off, self.ni = self.ni, self.ni + flat.size
        self.iparts.append(flat.astype(jnp.int32))
        return ("i", off, leaf.dtype, leaf.shape)

    def vectors(self):
        def cat(parts, n, dtype):
            size = _pow2(n)
            v = jnp.concatenate(parts) if parts else jnp.zeros((0,), dtype)
            return jnp.pad(v, (0, size - v.shape[0]))

        return cat(self.fparts, self.nf, self.fdtype), cat(self.iparts, self.ni, jnp.int32)


class _Leaves:
    """Shared leaves as one kernel argument each (``PACK = False``); 0-d leaves as ``(1,)``."""

    def __init__(self):
        self.arrays: list = []

    def add(self, leaf, per_step: bool = False):
        leaf = jnp.asarray(leaf)
        dtype, shape = leaf.dtype, leaf.shape[1:] if per_step else leaf.shape
        if dtype == jnp.bool_:
            leaf = leaf.astype(jnp.int32)
        if leaf.ndim == 0:
            leaf = leaf.reshape(1)
        self.arrays.append(leaf)
        return ("leaf", len(self.arrays) - 1, dtype, shape)


def _restore(v, dtype):
    """A loaded scalar back in its leaf's dtype (booleans travel as int32)."""
    if dtype == jnp.bool_:
        return v != 0
    return v if v.dtype == dtype else v.astype(dtype)


def _load_leaf(refs, slot, k=None) -> np.ndarray:
    """The entries of one shared leaf, from its own argument (at step ``k`` if per step)."""
    _, n, dtype, shape = slot
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(shape):
        full = ((k,) if k is not None else ()) + (idx if idx else ((0,) if k is None else ()))
        out[idx] = _restore(refs[n][full], dtype)
    return out


def _load(fref, iref, slot, base=0) -> np.ndarray:
    """The entries of one shared leaf (0-d values), from its slot; ``base`` may be traced."""
    kind, off, dtype, shape = slot
    ref = fref if kind == "f" else iref
    out = np.empty(shape, dtype=object)
    for n, idx in enumerate(np.ndindex(shape)):
        out[idx] = _restore(ref[base + off + n], dtype)
    return out


def batched_scan(
    step_fn: Callable,
    *,
    length: int,
    block: int = BLOCK,
    interpret: bool = False,
    num_warps: int | None = None,
    pack: bool | None = None,
) -> Callable:
    """A fused ``N``-sample, ``length``-step rollout of ``step_fn`` (see the module doc).

    Args:
      step_fn: ``step_fn(consts, carry, u_k, k, xs_k) -> (carry, y_k)`` for one sample:
        ``consts`` and ``xs_k`` (row ``k`` of ``xs``) shared by all samples, ``u_k`` the
        sample's control at step ``k`` (``(nu,)``), ``k`` an int32 scalar; ``carry`` and
        ``y_k`` pytrees of arrays.
      length: the number of steps ``T``.
      block: samples per program.
      interpret: run through Pallas's interpreter (any backend; for tests).
      num_warps: Triton's warps per program (``None``: Pallas's default).
      pack: pack the shared inputs into two vectors (``None``: :data:`PACK`).

    Returns:
      ``rollouts(consts, carry0, u, xs) -> ys`` with ``u`` ``(N, T, nu)``, ``xs`` a pytree of
      ``(T, ...)`` arrays and ``ys`` the pytree of ``y_k`` stacked to ``(N, T, ...)``, as
      ``vmap(lambda u: lax.scan(step, carry0, (u, arange(T), xs))[1])`` gives it.

    Raises:
      NotImplementedError: if the step uses a primitive that cannot be fused (see
        :mod:`mppi_jax.fused.scalarize`); the caller can use the plain path instead.
    """
    T = int(length)
    pack = PACK if pack is None else bool(pack)

    def rollouts(consts, carry0, u, xs):
        u = jnp.asarray(u)
        N, T_u, nu = u.shape
        if T_u != T:
            raise ValueError(f"u has {T_u} steps; this rollout was built for length={T}.")
        fdtype = u.dtype
        c_leaves, c_tree = jax.tree_util.tree_flatten(consts)
        x_leaves, x_tree = jax.tree_util.tree_flatten(carry0)
        s_leaves, s_tree = jax.tree_util.tree_flatten(xs)
        for v in s_leaves:
            if jnp.shape(v)[:1] != (T,):
                raise ValueError(
                    f"an xs leaf has shape {jnp.shape(v)}; its first axis must be {T}."
                )
        if pack:
            pk = _Packer(fdtype)
            c_slots = [pk.add(v) for v in c_leaves]
            x_slots = [pk.add(v) for v in x_leaves]
            # Per-step shared leaves: step k's entries at offset + k * size.
            s_slots = []
            for v in s_leaves:
                kind, off, dtype, _ = pk.add(v)
                shape = jnp.shape(v)[1:]
                s_slots.append(((kind, off, dtype, shape), int(np.prod(shape))))
            shared = list(pk.vectors())

            def load_all(refs, k):
                return (
                    [_load(refs[0], refs[1], sl) for sl in c_slots],
                    [_load(refs[0], refs[1], sl) for sl in x_slots],
                    lambda k: [_load(refs[0], refs[1], sl, k * n) for sl, n in s_slots],
                )
        else:
            lv = _Leaves()
            c_slots = [lv.add(v) for v in c_leaves]
            x_slots = [lv.add(v) for v in x_leaves]
            s_slots = [(lv.add(v, per_step=True), None) for v in s_leaves]
            shared = lv.arrays

            def load_all(refs, k):
                return (
                    [_load_leaf(refs, sl) for sl in c_slots],
                    [_load_leaf(refs, sl) for sl in x_slots],
                    lambda k: [_load_leaf(refs, sl, k) for sl, _ in s_slots],
                )

        # The step's abstract signature (per sample) and its outputs' layout.
        avals = (
            [jax.ShapeDtypeStruct(s[3], s[2]) for s in c_slots]
            + [jax.ShapeDtypeStruct(s[3], s[2]) for s in x_slots]
            + [jax.ShapeDtypeStruct((nu,), fdtype), jax.ShapeDtypeStruct((), jnp.int32)]
            + [jax.ShapeDtypeStruct(s[0][3], s[0][2]) for s in s_slots]
        )
        nc, nx = len(c_slots), len(x_slots)

        trees = {}

        def flat_step_kept(*args):
            cs = jax.tree_util.tree_unflatten(c_tree, args[:nc])
            x = jax.tree_util.tree_unflatten(x_tree, args[nc : nc + nx])
            s = jax.tree_util.tree_unflatten(s_tree, args[nc + nx + 2 :])
            x1, y = step_fn(cs, x, args[nc + nx], args[nc + nx + 1], s)
            x1_leaves, x1_tree = jax.tree_util.tree_flatten(x1)
            if x1_tree != x_tree:
                raise ValueError(f"step_fn changed the carry's structure: {x_tree} -> {x1_tree}.")
            y_leaves, trees["y"] = jax.tree_util.tree_flatten(y)
            return x1_leaves, y_leaves

        closed = jax.make_jaxpr(flat_step_kept)(*avals)
        y_avals = [v.aval for v in closed.jaxpr.outvars[nx:]]
        y_tree = trees["y"]
        y_sizes = [int(np.prod(a.shape)) for a in y_avals]
        m = sum(y_sizes)
        rows_in, rows_out = _pow2(T * nu), _pow2(T * m)
        n_pad = -(-N // block) * block
        u_rows = jnp.transpose(u, (1, 2, 0)).reshape(T * nu, N)
        u_rows = jnp.pad(u_rows, ((0, rows_in - T * nu), (0, n_pad - N)))

        n_shared = len(shared)

        def kernel(*refs):
            uref, oref = refs[n_shared], refs[n_shared + 1]
            cs, x0, per_step = load_all(refs[:n_shared], None)

            def blocks(arr, dtype):
                return [jnp.broadcast_to(jnp.asarray(e, dtype), (block,)) for e in arr.reshape(-1)]

            carry = tuple(v for s, a in zip(x_slots, x0) for v in blocks(a, s[2]))

            def body(k, carry):
                xs_e, pos = [], 0
                for s in x_slots:
                    n = int(np.prod(s[3]))
                    arr = np.empty(s[3], dtype=object)
                    for i, idx in enumerate(np.ndindex(s[3])):
                        arr[idx] = carry[pos + i]
                    xs_e.append(arr)
                    pos += n
                u_k = np.empty((nu,), dtype=object)
                for j in range(nu):
                    u_k[j] = uref[k * nu + j, :]
                s_e = per_step(k)
                k_e = np.empty((), dtype=object)
                k_e[()] = k.astype(jnp.int32)
                x1, y = _split(sc.evaluate_closed(closed, cs + xs_e + [u_k, k_e] + s_e), nx)
                row = 0
                for arr in y:
                    for e in arr.reshape(-1):
                        v = jnp.broadcast_to(jnp.asarray(e).astype(fdtype), (block,))
                        oref[k * m + row, :] = v
                        row += 1
                return tuple(v for s, arr in zip(x_slots, x1) for v in blocks(arr, s[2]))

            jax.lax.fori_loop(0, T, body, carry)

        spec_u = pl.BlockSpec((rows_in, block), lambda i: (0, i))
        spec_o = pl.BlockSpec((rows_out, block), lambda i: (0, i))
        specs = [pl.BlockSpec(a.shape, lambda i, nd=a.ndim: (0,) * nd) for a in shared]
        kw = {}
        if not interpret:
            # Triton, always: Pallas's other GPU backend (Mosaic GPU) wants tiled copies
            # to shared memory, not a lane per sample.
            tp = {} if num_warps is None else {"num_warps": num_warps}
            kw["compiler_params"] = pltriton.CompilerParams(**tp)
        out = pl.pallas_call(
            kernel,
            out_shape=jax.ShapeDtypeStruct((rows_out, n_pad), fdtype),
            grid=(n_pad // block,),
            in_specs=specs + [spec_u],
            out_specs=spec_o,
            interpret=interpret,
            **kw,
        )(*shared, u_rows)
        out = out[: T * m, :N].reshape(T, m, N)
        ys, row = [], 0
        for a, size in zip(y_avals, y_sizes):
            leaf = out[:, row : row + size, :].reshape((T,) + a.shape + (N,))
            leaf = jnp.moveaxis(leaf, -1, 0)
            ys.append(leaf.astype(a.dtype) if a.dtype != jnp.bool_ else leaf != 0)
            row += size
        return jax.tree_util.tree_unflatten(y_tree, ys)

    return rollouts


def _split(outs, nx):
    """The step's flat outputs split into the carry's leaves and the outputs' leaves."""
    return outs[:nx], outs[nx:]


def call(fn: Callable, *, interpret: bool = False, pack: bool | None = None) -> Callable:
    """``fn`` as one single-program Pallas kernel (small, sample-independent work).

    A tick's work outside the rollouts (the task's plan, the holding torque, the
    prediction behind ``q_des``) is a few thousand operations on scalars; as XLA compiles
    it, it is dozens of tiny kernels on a GPU, each a launch. Here it is one: every input
    scalar is loaded once, ``fn`` is evaluated entry by entry
    (:mod:`mppi_jax.fused.scalarize`), and every output scalar stored.

    Args:
      fn: a pure function of pytrees of arrays, returning a pytree of arrays; floating
        inputs and outputs in one float dtype (the first floating input's), integers and
        booleans of any width (carried as int32).
      interpret: run through Pallas's interpreter (any backend; for tests).
      pack: pack the inputs and outputs into vectors (``None``: :data:`PACK`).

    Returns:
      A function with ``fn``'s signature and results.

    Raises:
      NotImplementedError: if ``fn`` uses a primitive that cannot be fused.
    """

    def wrapped(*args):
        leaves, in_tree = jax.tree_util.tree_flatten(args)
        leaves = [jnp.asarray(v) for v in leaves]
        fdtype = next((v.dtype for v in leaves if _is_float(v.dtype)), jnp.dtype(jnp.float32))
        use_pack = PACK if pack is None else bool(pack)
        if use_pack:
            pk = _Packer(fdtype)
            slots = [pk.add(v) for v in leaves]
            shared = list(pk.vectors())

            def load(refs):
                return [_load(refs[0], refs[1], sl) for sl in slots]
        else:
            lv = _Leaves()
            slots = [lv.add(v) for v in leaves]
            shared = lv.arrays

            def load(refs):
                return [_load_leaf(refs, sl) for sl in slots]

        avals = [jax.ShapeDtypeStruct(sl[3], sl[2]) for sl in slots]
        trees = {}

        def flat_fn(*flat):
            out = fn(*jax.tree_util.tree_unflatten(in_tree, flat))
            out_leaves, trees["out"] = jax.tree_util.tree_flatten(out)
            return out_leaves

        closed = jax.make_jaxpr(flat_fn)(*avals)
        out_avals = [v.aval for v in closed.jaxpr.outvars]
        n_in = len(shared)
        kw = {} if interpret else {"compiler_params": pltriton.CompilerParams(num_warps=1)}

        if use_pack:
            out_slots, nf, ni = [], 0, 0
            for a in out_avals:
                size = int(np.prod(a.shape))
                if _is_float(a.dtype):
                    out_slots.append(("f", nf, a.dtype, a.shape))
                    nf += size
                else:
                    out_slots.append(("i", ni, a.dtype, a.shape))
                    ni += size

            def kernel(*refs):
                outs = sc.evaluate_closed(closed, load(refs[:n_in]))
                fo, io = refs[n_in], refs[n_in + 1]
                for (kind, off, _, _), arr in zip(out_slots, outs):
                    ref, dt = (fo, fdtype) if kind == "f" else (io, jnp.int32)
                    for n, e in enumerate(arr.reshape(-1)):
                        ref[off + n] = jnp.asarray(e).astype(dt)

            fo, io = pl.pallas_call(
                kernel,
                out_shape=(
                    jax.ShapeDtypeStruct((_pow2(nf),), fdtype),
                    jax.ShapeDtypeStruct((_pow2(ni),), jnp.int32),
                ),
                interpret=interpret,
                **kw,
            )(*shared)
            res = []
            for kind, off, dtype, shape in out_slots:
                size = int(np.prod(shape))
                v = (fo if kind == "f" else io)[off : off + size].reshape(shape)
                res.append(v != 0 if dtype == jnp.bool_ else v.astype(dtype))
            return jax.tree_util.tree_unflatten(trees["out"], res)

        # One output per leaf, in its own dtype (booleans as int32), 0-d ones as (1,).
        stored = [jnp.int32 if a.dtype == jnp.bool_ else a.dtype for a in out_avals]

        def kernel(*refs):
            outs = sc.evaluate_closed(closed, load(refs[:n_in]))
            for ref, arr, dt in zip(refs[n_in:], outs, stored):
                for idx in np.ndindex(arr.shape):
                    ref[idx if idx else (0,)] = jnp.asarray(arr[idx]).astype(dt)

        res = pl.pallas_call(
            kernel,
            out_shape=[
                jax.ShapeDtypeStruct(a.shape or (1,), dt) for a, dt in zip(out_avals, stored)
            ],
            interpret=interpret,
            **kw,
        )(*shared)
        res = [
            (r != 0 if a.dtype == jnp.bool_ else r).reshape(a.shape) for r, a in zip(res, out_avals)
        ]
        return jax.tree_util.tree_unflatten(trees["out"], res)

    return wrapped
