"""Evaluate a small-array jaxpr one scalar at a time: the body of a fused GPU kernel.

A rollout step of a planar tree is a few thousand scalar operations on arrays of a few
entries (``q`` of 5, ``M`` of 5 x 5). A GPU kernel in which each sample is one lane wants the
opposite layout: one register vector per *scalar* of the step, holding that scalar for a
block of samples. :func:`evaluate` gets there without rewriting the step: it walks the
step's jaxpr, keeps every array as a NumPy object array of its entries, and applies each
primitive entry by entry. An entry is one of

- a NumPy scalar: a constant known while tracing (folded at once, so static structure such
  as ``eye(nv) * held`` or index arithmetic costs nothing in the kernel);
- a 0-d JAX value: the same for every sample (the tick's start state, a parameter);
- a 1-d JAX value of length ``block``: one value per sample of the block.

Structural primitives (reshape, slice, concatenate, broadcast, transpose, gather and
dynamic slices with constant indices, ...) move entries and compute nothing: they are run on
arrays of entry *positions*, and the result maps positions back to entries. ``dot_general``
and the reductions become sums of products in a fixed order, skipping constant zeros. Calls
(``jit``, ``custom_jvp_call``, ...) are inlined, ``scan`` is unrolled, ``cond`` on a
constant index takes its branch and otherwise computes every branch and selects.

The result is the same arithmetic as the plain program, operation by operation, except
where XLA would reorder a sum (``dot_general``, reductions): equal to rounding. A primitive
outside this set raises ``NotImplementedError`` naming it, so a caller can fall back to the
plain path. Only the JAX core is imported: this module knows nothing of robots.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend import core as jcore

__all__ = ["evaluate", "evaluate_closed", "entries", "assemble", "is_constant", "SUPPORTED_CALLS"]

#: Primitives whose sub-jaxpr is inlined (the parameter holding it is found by name).
SUPPORTED_CALLS = (
    "jit",
    "pjit",
    "closed_call",
    "core_call",
    "custom_jvp_call",
    "custom_vjp_call",
    "custom_vjp_call_jaxpr",
    "remat",
    "checkpoint",
)

# Primitives that only move entries. Their non-array operands (indices) must be constant.
_STRUCTURAL = {
    "broadcast_in_dim",
    "reshape",
    "squeeze",
    "expand_dims",
    "transpose",
    "slice",
    "concatenate",
    "pad",
    "rev",
    "dynamic_slice",
    "dynamic_update_slice",
    "gather",
    "scatter",
    "split",
    "stack",
    "unstack",
    "copy",
    "copy_p",
    "optimization_barrier",
}
# Operand positions of the structural primitives that are indices, not data.
_INDEX_OPERANDS = {
    "dynamic_slice": lambda n: range(1, n),
    "dynamic_update_slice": lambda n: range(2, n),
    "gather": lambda n: (1,),
    "scatter": lambda n: (1,),
}

_REDUCE = {
    "reduce_sum": lax.add,
    "reduce_max": lax.max,
    "reduce_min": lax.min,
    "reduce_prod": lax.mul,
    "reduce_and": lax.bitwise_and,
    "reduce_or": lax.bitwise_or,
}
_CUMULATIVE = {"cumsum": lax.add, "cumprod": lax.mul, "cummax": lax.max, "cummin": lax.min}


def is_constant(e) -> bool:
    """Whether an entry is known while tracing (a NumPy scalar)."""
    return isinstance(e, (np.generic, bool, int, float))


def entries(x, dtype=None) -> np.ndarray:
    """An object array of the entries of ``x`` (a JAX or NumPy array, or a Python number).

    NumPy values become constant entries; a JAX array of shape ``s`` becomes ``s`` 0-d JAX
    entries (concrete JAX arrays are constants).
    """
    if not isinstance(x, jax.core.Tracer):
        a = np.asarray(x, dtype=dtype)
        out = np.empty(a.shape, dtype=object)
        for i in np.ndindex(a.shape):
            out[i] = a[i]
        return out
    x = jnp.asarray(x, dtype=dtype)
    out = np.empty(x.shape, dtype=object)
    for i in np.ndindex(x.shape):
        out[i] = x[i] if x.ndim else x
    return out


def assemble(arr: np.ndarray, dtype, block: int | None = None):
    """Stacks an object array of entries back into one JAX array ``arr.shape (+ (block,))``."""
    shape = (block,) if block else ()
    flat = [jnp.broadcast_to(jnp.asarray(e, dtype), shape) for e in arr.reshape(-1)]
    if not flat:
        return jnp.zeros(arr.shape + shape, dtype)
    return jnp.stack(flat).reshape(arr.shape + shape)


def _shape_of(entries_: Sequence[Any]) -> tuple[int, ...]:
    shape = ()
    for e in entries_:
        s = np.shape(e)
        if s:
            shape = s
    return shape


def _bind(prim, ins: Sequence[Any], params: dict, dtypes=None):
    """One primitive on one entry per operand (constants folded)."""
    if all(is_constant(e) for e in ins):
        with jax.ensure_compile_time_eval():
            out = prim.bind(*[jnp.asarray(e) for e in ins], **params)
        return np.asarray(out)[()]
    shape = _shape_of(ins)
    args = []
    for e, dt in zip(ins, dtypes or [None] * len(ins)):
        v = jnp.asarray(e, dt)
        args.append(jnp.broadcast_to(v, shape) if v.shape != shape else v)
    return prim.bind(*args, **params)


def _op(fn, *ins):
    """``fn`` (a ``lax`` function) on entries, folded when they are all constants."""
    if all(is_constant(e) for e in ins):
        with jax.ensure_compile_time_eval():
            return np.asarray(fn(*[jnp.asarray(e) for e in ins]))[()]
    shape = _shape_of(ins)
    return fn(*[jnp.broadcast_to(jnp.asarray(e), shape) for e in ins])


def _const_value(arr: np.ndarray, dtype) -> np.ndarray:
    if not all(is_constant(e) for e in arr.reshape(-1)):
        raise NotImplementedError("an index operand computed from traced values")
    return np.asarray([np.asarray(e) for e in arr.reshape(-1)], dtype=dtype).reshape(arr.shape)


def _dynamic_by_select(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    """A dynamic slice or update at traced starts: every in-range start, then a selection.

    As XLA does, each start is clamped to ``[0, dim - size]``; the result for each
    combination of starts is the constant-start result, and the traced starts pick one.
    """
    name = eqn.primitive.name
    first = 1 if name == "dynamic_slice" else 2
    operand = ins[0]
    sizes = eqn.params["slice_sizes"] if name == "dynamic_slice" else ins[1].shape
    starts = [a.reshape(()) for a in ins[first:]]
    ranges = []
    for d, st in enumerate(starts):
        e = st[()]
        top = operand.shape[d] - sizes[d]
        ranges.append([int(np.clip(np.asarray(e), 0, top))] if is_constant(e) else range(top + 1))
    result = None
    for combo in np.ndindex(*[len(r) for r in ranges]):
        values = [r[i] for r, i in zip(ranges, combo)]
        fixed = [
            entries(np.asarray(v, eqn.invars[first + d].aval.dtype)) for d, v in enumerate(values)
        ]
        (res,) = _structural(eqn, ins[:first] + fixed)
        if result is None:
            result = res
            continue
        hit = None
        for d, (st, v) in enumerate(zip(starts, values)):
            e = st[()]
            if is_constant(e):
                continue
            top = operand.shape[d] - sizes[d]
            c = _bind(
                lax.clamp_p, [np.asarray(0, e.dtype)[()], e, np.asarray(top, e.dtype)[()]], {}
            )
            eq = _op(lax.eq, c, np.asarray(v, e.dtype)[()])
            hit = eq if hit is None else _op(lax.bitwise_and, hit, eq)
        pred = np.empty((), dtype=object)
        pred[()] = hit
        result = _select(pred, [result, res])
    return [result]


def _structural(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    """Runs a structural primitive on entry positions, then maps positions back to entries."""
    name = eqn.primitive.name
    if name in ("dynamic_slice", "dynamic_update_slice"):
        first = 1 if name == "dynamic_slice" else 2
        if not all(is_constant(a[()]) for a in ins[first:]):
            return _dynamic_by_select(eqn, ins)
    index_ops = set(_INDEX_OPERANDS.get(name, lambda n: ())(len(ins)))
    pool: list[Any] = []
    args = []
    for k, (arr, v) in enumerate(zip(ins, eqn.invars)):
        if k in index_ops:
            args.append(_const_value(arr, v.aval.dtype))
            continue
        ids = np.arange(len(pool), len(pool) + arr.size, dtype=np.int32).reshape(arr.shape)
        pool.extend(arr.reshape(-1))
        args.append(ids)
    params = dict(eqn.params)
    if name == "gather" and "fill_value" in params:
        params["fill_value"] = None
    with jax.ensure_compile_time_eval():
        out = eqn.primitive.bind(*[jnp.asarray(a) for a in args], **params)
    outs = out if eqn.primitive.multiple_results else [out]
    result = []
    for o in outs:
        ids = np.asarray(o)
        arr = np.empty(ids.shape, dtype=object)
        for i in np.ndindex(ids.shape):
            arr[i] = pool[int(ids[i])]
        result.append(arr)
    return result


def _elementwise(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    shape = np.broadcast_shapes(*[a.shape for a in ins]) if ins else ()
    ins = [np.broadcast_to(a, shape) for a in ins]
    dtypes = [v.aval.dtype for v in eqn.invars]
    out = np.empty(shape, dtype=object)
    for i in np.ndindex(shape):
        out[i] = _bind(eqn.primitive, [a[i] for a in ins], eqn.params, dtypes)
    return [out]


def _add(a, b):
    if is_constant(a) and np.asarray(a) == 0:
        return b
    if is_constant(b) and np.asarray(b) == 0:
        return a
    return _op(lax.add, a, b)


def _mul(a, b):
    if (is_constant(a) and np.asarray(a) == 0) or (is_constant(b) and np.asarray(b) == 0):
        return None  # an exact zero term (finite factors assumed, as in linalg.matmul)
    return _op(lax.mul, a, b)


def _dot_general(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    lhs, rhs = ins
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    L = np.transpose(lhs, list(lb) + lf + list(lc))
    R = np.transpose(rhs, list(rb) + rf + list(rc))
    nb, nlf, nrf = len(lb), len(lf), len(rf)
    bshape, lfs, rfs = L.shape[:nb], L.shape[nb : nb + nlf], R.shape[nb : nb + nrf]
    cshape = L.shape[nb + nlf :]
    dtype = eqn.outvars[0].aval.dtype
    zero = np.zeros((), dtype)[()]
    out = np.empty(bshape + lfs + rfs, dtype=object)
    for b in np.ndindex(bshape):
        for i in np.ndindex(lfs):
            for j in np.ndindex(rfs):
                acc = None
                for c in np.ndindex(cshape):
                    t = _mul(L[b + i + c], R[b + j + c])
                    if t is not None:
                        acc = t if acc is None else _add(acc, t)
                out[b + i + j] = zero if acc is None else _convert(acc, dtype)
    return [out]


def _convert(e, dtype):
    if is_constant(e):
        return np.asarray(e).astype(dtype)[()]
    return e if e.dtype == dtype else e.astype(dtype)


def _reduce(eqn, ins: list[np.ndarray], op) -> list[np.ndarray]:
    (x,) = ins
    axes = tuple(eqn.params["axes"])
    keep = [d for d in range(x.ndim) if d not in axes]
    X = np.transpose(x, keep + list(axes))
    rshape = X.shape[len(keep) :]
    out = np.empty(X.shape[: len(keep)], dtype=object)
    for i in np.ndindex(out.shape):
        acc = None
        for r in np.ndindex(rshape):
            e = X[i + r]
            if acc is None:
                acc = e
            elif op is lax.add:
                acc = _add(acc, e)
            else:
                acc = _op(op, acc, e)
        if acc is None:  # an empty reduction: the operation's identity
            dtype = eqn.outvars[0].aval.dtype
            ident = {lax.add: 0, lax.mul: 1, lax.bitwise_or: 0, lax.bitwise_and: -1}
            if op in ident:
                acc = np.asarray(ident[op]).astype(dtype)[()]
            else:
                info = np.finfo(dtype) if jnp.issubdtype(dtype, jnp.floating) else np.iinfo(dtype)
                acc = np.asarray(info.min if op is lax.max else info.max, dtype)[()]
        out[i] = acc
    return [out]


def _argminmax(eqn, ins: list[np.ndarray], take_max: bool) -> list[np.ndarray]:
    (x,) = ins
    (axis,) = eqn.params["axes"]
    itype = eqn.params["index_dtype"]
    X = np.moveaxis(x, axis, -1)
    out = np.empty(X.shape[:-1], dtype=object)
    for i in np.ndindex(out.shape):
        best, idx = X[i + (0,)], np.asarray(0, itype)[()]
        for k in range(1, X.shape[-1]):
            e = X[i + (k,)]
            better = _op(lax.gt if take_max else lax.lt, e, best)
            best = _bind(lax.select_n_p, [better, best, e], {})
            idx = _bind(lax.select_n_p, [better, idx, np.asarray(k, itype)[()]], {})
        out[i] = idx
    return [out]


def _cumulative(eqn, ins: list[np.ndarray], op) -> list[np.ndarray]:
    (x,) = ins
    axis, reverse = eqn.params["axis"], eqn.params.get("reverse", False)
    X = np.moveaxis(x, axis, -1).copy()
    order = range(X.shape[-1] - 1, -1, -1) if reverse else range(X.shape[-1])
    for i in np.ndindex(X.shape[:-1]):
        acc = None
        for k in order:
            acc = X[i + (k,)] if acc is None else _op(op, acc, X[i + (k,)])
            X[i + (k,)] = acc
    return [np.moveaxis(X, -1, axis)]


def _sub_jaxpr(eqn):
    for key in ("jaxpr", "call_jaxpr", "fun_jaxpr"):
        j = eqn.params.get(key)
        if j is None:
            continue
        if isinstance(j, jcore.ClosedJaxpr):
            return j.jaxpr, [entries(c) for c in j.consts]
        return j, []
    raise NotImplementedError(f"{eqn.primitive.name}: no sub-jaxpr found")


def _select(pred, cases: list[np.ndarray]) -> np.ndarray:
    shape = np.broadcast_shapes(pred.shape, *[c.shape for c in cases])
    pred = np.broadcast_to(pred, shape)
    cases = [np.broadcast_to(c, shape) for c in cases]
    out = np.empty(shape, dtype=object)
    for i in np.ndindex(shape):
        p = pred[i]
        if is_constant(p):
            out[i] = cases[int(np.asarray(p))][i]
        else:
            out[i] = _bind(lax.select_n_p, [p] + [c[i] for c in cases], {})
    return out


def _cond(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    index, ops = ins[0], ins[1:]
    branches = eqn.params["branches"]
    (idx,) = index.reshape(-1)
    if is_constant(idx):
        b = branches[int(np.clip(np.asarray(idx), 0, len(branches) - 1))]
        return _eval(b.jaxpr, [entries(c) for c in b.consts], ops)
    outs = [_eval(b.jaxpr, [entries(c) for c in b.consts], ops) for b in branches]
    top = np.asarray(len(branches) - 1, idx.dtype)[()]
    pred = np.empty((), dtype=object)
    pred[()] = _bind(lax.clamp_p, [np.asarray(0, idx.dtype)[()], idx, top], {})
    return [_select(pred, [o[k] for o in outs]) for k in range(len(outs[0]))]


def _scan(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    p = eqn.params
    length = p["length"]
    if "num_consts" in p:
        nc, ncarry = p["num_consts"], p["num_carry"]
    else:  # newer JAX: read the layout off the shapes (only the xs and ys are stacked)
        body_out, body_in = p["jaxpr"].jaxpr.outvars, p["jaxpr"].jaxpr.invars
        ncarry = 0
        while ncarry < len(body_out) and (
            eqn.outvars[ncarry].aval.shape == body_out[ncarry].aval.shape
        ):
            ncarry += 1
        nxs = sum(a.aval.shape != b.aval.shape for a, b in zip(eqn.invars, body_in))
        nc = len(eqn.invars) - ncarry - nxs
    consts, carry, xs = ins[:nc], ins[nc : nc + ncarry], ins[nc + ncarry :]
    body = p["jaxpr"]
    bconsts = [entries(c) for c in body.consts]
    ys = []
    order = range(length - 1, -1, -1) if p.get("reverse") else range(length)
    for t in order:
        out = _eval(body.jaxpr, bconsts, consts + carry + [x[t] for x in xs])
        carry, y = out[:ncarry], out[ncarry:]
        ys.append(y)
    if p.get("reverse"):
        ys = ys[::-1]
    stacked = []
    for k, v in enumerate(eqn.outvars[ncarry:]):
        arr = np.empty(v.aval.shape, dtype=object)
        for t in range(length):
            arr[t] = ys[t][k]
        stacked.append(arr)
    return list(carry) + stacked


def _while(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    p = eqn.params
    if "cond_nconsts" in p:
        cn, bn = p["cond_nconsts"], p["body_nconsts"]
    else:  # derived from the jaxprs: each takes its consts, then the carry
        ncarry = len(p["body_jaxpr"].jaxpr.outvars)
        cn = len(p["cond_jaxpr"].jaxpr.invars) - ncarry
        bn = len(p["body_jaxpr"].jaxpr.invars) - ncarry
    cconsts, bconsts, carry = ins[:cn], ins[cn : cn + bn], ins[cn + bn :]
    cj, bj = p["cond_jaxpr"], p["body_jaxpr"]
    for _ in range(100_000):
        (flag,) = _eval(cj.jaxpr, [entries(c) for c in cj.consts], cconsts + carry)
        (f,) = flag.reshape(-1)
        if not is_constant(f):
            raise NotImplementedError("while_loop with a condition on traced values")
        if not bool(np.asarray(f)):
            return carry
        carry = _eval(bj.jaxpr, [entries(c) for c in bj.consts], bconsts + carry)
    raise NotImplementedError("while_loop of more than 100,000 iterations")


def _iota(eqn, ins):
    p = eqn.params
    with jax.ensure_compile_time_eval():
        val = lax.iota(p["dtype"], p["shape"][p["dimension"]])
    shape = p["shape"]
    a = np.asarray(val).reshape([-1 if d == p["dimension"] else 1 for d in range(len(shape))])
    return [entries(np.broadcast_to(a, shape))]


def _eval(jaxpr, consts: list[np.ndarray], args: list[np.ndarray]) -> list[np.ndarray]:
    env: dict = {}

    def read(v):
        if isinstance(v, jcore.Literal):
            return entries(np.asarray(v.val, dtype=v.aval.dtype))
        return env[v]

    for v, x in zip(jaxpr.constvars, consts):
        env[v] = x
    for v, x in zip(jaxpr.invars, args):
        env[v] = x
    for eqn in jaxpr.eqns:
        ins = [read(v) for v in eqn.invars]
        outs = _apply(eqn, ins)
        for v, o in zip(eqn.outvars, outs):
            if not isinstance(v, jcore.DropVar):
                env[v] = o
    return [read(v) for v in jaxpr.outvars]


def _apply(eqn, ins: list[np.ndarray]) -> list[np.ndarray]:
    name = eqn.primitive.name
    if name in _STRUCTURAL:
        return _structural(eqn, ins)
    if name == "dot_general":
        return _dot_general(eqn, ins)
    if name in _REDUCE:
        return _reduce(eqn, ins, _REDUCE[name])
    if name in ("argmax", "argmin"):
        return _argminmax(eqn, ins, name == "argmax")
    if name in _CUMULATIVE:
        return _cumulative(eqn, ins, _CUMULATIVE[name])
    if name == "iota":
        return _iota(eqn, ins)
    if name == "cond":
        return _cond(eqn, ins)
    if name == "scan":
        return _scan(eqn, ins)
    if name == "while":
        return _while(eqn, ins)
    if name == "select_n":
        return [_select(ins[0], ins[1:])]
    if name in SUPPORTED_CALLS:
        sub, consts = _sub_jaxpr(eqn)
        n = len(sub.invars)
        return _eval(sub, consts, ins[len(ins) - n :])
    if name in ("stop_gradient",):
        return ins
    if eqn.primitive.multiple_results or name in _UNSUPPORTED or not _is_elementwise(eqn):
        raise NotImplementedError(f"primitive {name!r} cannot be evaluated entry by entry")
    return _elementwise(eqn, ins)


def _is_elementwise(eqn) -> bool:
    """Whether an unlisted primitive can be taken entry by entry.

    Every operand must broadcast to the result's shape at the same rank (size-1 axes
    stretched, as JAX's elementwise primitives allow) or be a scalar: a primitive that
    changes shapes otherwise and is not in the lists above is refused, not guessed at.
    """
    (out,) = eqn.outvars
    shape = out.aval.shape

    def fits(s):
        return s == () or (len(s) == len(shape) and all(a in (1, b) for a, b in zip(s, shape)))

    return all(fits(v.aval.shape) for v in eqn.invars)


_UNSUPPORTED = {
    "sort",
    "random_bits",
    "random_seed",
    "random_wrap",
    "random_unwrap",
    "threefry2x32",
    "conv_general_dilated",
    "reduce_window",
    "fft",
    "cholesky",
    "triangular_solve",
    "lu",
    "eigh",
    "svd",
    "qr",
    "scatter-add",
    "scatter_add",
    "scatter_mul",
    "scatter_min",
    "scatter_max",
    "custom_linear_solve",
    "cumlogsumexp",
    "argsort",
    "top_k",
    "approx_top_k",
    "rng_bit_generator",
    "rng_uniform",
    "reduce",
    "reduce_xor",
    "reduce_window_sum",
    "select_and_scatter_add",
    "tridiagonal_solve",
    "eig",
    "schur",
    "householder_product",
    "psum",
    "pmax",
    "pmin",
    "all_gather",
    "all_to_all",
    "ppermute",
    "axis_index",
    "pure_callback",
    "io_callback",
    "debug_callback",
}


def evaluate(fn: Callable, avals: Sequence, args: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Evaluates ``fn`` entry by entry.

    Args:
      fn: a function of flat array arguments (as ``jax.make_jaxpr`` takes them).
      avals: their abstract values (``jax.ShapeDtypeStruct``), the per-sample shapes.
      args: per argument, an object array of entries of that shape.

    Returns:
      Per flat output of ``fn``, an object array of entries.

    Raises:
      NotImplementedError: naming a primitive that cannot be evaluated this way.
    """
    closed = jax.make_jaxpr(fn)(*avals)
    return _eval(closed.jaxpr, [entries(c) for c in closed.consts], list(args))


def evaluate_closed(closed, args: Sequence[np.ndarray]) -> list[np.ndarray]:
    """:func:`evaluate` of an already traced ``jax.core.ClosedJaxpr``."""
    return _eval(closed.jaxpr, [entries(c) for c in closed.consts], list(args))
