"""The task seam: cost terms weighed by name, and a task extended by terms of a user's own.

A :class:`mppi_jax.types.Task` returns its cost terms as a dict (so they can be logged and
weighted by name, as mujoco_playground's reward dicts are); its parameters carry a
``weights`` dict with one scale per term. :func:`weighted_sum` is how the controller turns
the terms into a cost; :func:`add_terms` builds a new task from an existing one and a few
terms of the user's, without touching either the task or the controller.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax.types import Task

__all__ = ["Task", "weighted_sum", "add_terms", "check_weights", "check_scalar", "check_array"]


def weighted_sum(terms: Mapping[str, jax.Array], weights: Mapping[str, jax.Array]) -> jax.Array:
    """``sum(weights[name] * value)`` over the terms, in their order.

    Raises:
      ValueError: if a term has no weight (the message names it and the weights there are).
    """
    missing = [n for n in terms if n not in weights]
    if missing:
        raise ValueError(
            f"cost terms {missing} have no weight; the task's weights are {sorted(weights)}: "
            "give each term a weight (make_params(weights={...}))."
        )
    total = None
    for name, value in terms.items():
        part = weights[name] * value
        total = part if total is None else total + part
    return jnp.zeros(()) if total is None else total


def check_scalar(name: str, value, dtype, *, low=0.0, strict=False, allow_inf=False) -> np.ndarray:
    """A scalar parameter as an array of ``dtype``, checked after the cast.

    Checked in the float type it will be used in, so that a value that overflows (becomes
    inf) or underflows (becomes 0) there is refused, not found as a NaN later.

    Args:
      name: the parameter's name (for the message).
      value: a real number (a bool is refused).
      dtype: the robot's float type.
      low: the smallest value allowed.
      strict: ``value > low`` instead of ``>=``.
      allow_inf: ``+inf`` allowed (a cap that is then off).

    Raises:
      ValueError: naming the parameter, its value and what it must be.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating, np.ndarray, jax.Array)
    ):
        raise ValueError(f"{name}={value!r} must be a real number, not {type(value).__name__}.")
    raw = np.asarray(value, dtype=float)
    if raw.shape != ():
        raise ValueError(f"{name}={value!r} must be a scalar; got shape {raw.shape}.")
    with np.errstate(over="ignore"):  # an overflow is reported below, by name
        cast = np.asarray(raw, dtype=dtype)
    rel = ">" if strict else ">="
    what = f"finite and {rel} {low:g}" + (" (inf: no cap)" if allow_inf else "")
    finfo = np.finfo(dtype)
    if np.isnan(cast) or (np.isinf(cast) and not (allow_inf and raw > 0)):
        raise ValueError(
            f"{name}={value!r} must be {what}; in {np.dtype(dtype).name} (largest "
            f"{float(finfo.max):.3g}) it is {float(cast)!r}."
        )
    if raw > 0 and cast == 0:
        raise ValueError(
            f"{name}={value!r} underflows to 0 in {np.dtype(dtype).name} (smallest normal "
            f"{float(finfo.tiny):.3g}): use a larger value."
        )
    if (cast <= low) if strict else (cast < low):
        raise ValueError(f"{name}={value!r} must be {what}.")
    return cast


def check_array(name: str, value, shape: tuple, dtype, what: str) -> np.ndarray:
    """A real array of ``shape``, finite in ``dtype`` (bools and strings refused).

    Args:
      name: the parameter's name (for the message).
      value: array-like.
      shape: the shape it must have (``-1`` entries match any length).
      dtype: the robot's float type.
      what: what it is, for the message (e.g. "a base position (x, z) in metres").

    Raises:
      ValueError: naming the parameter, what it must be and what it got.
    """
    raw = np.asarray(value)
    if (
        raw.dtype.kind not in "iuf"
        or raw.ndim != len(shape)
        or any(s not in (-1, n) for s, n in zip(shape, raw.shape))
    ):
        raise ValueError(
            f"{name}={value!r} must be {what}, real numbers of shape {shape}; got "
            f"{raw.dtype.name} of shape {raw.shape}."
        )
    with np.errstate(over="ignore"):
        cast = raw.astype(dtype)
    if not np.all(np.isfinite(cast)):
        raise ValueError(
            f"{name}={raw.tolist()} must be {what}, finite in {np.dtype(dtype).name} (largest "
            f"{float(np.finfo(dtype).max):.3g})."
        )
    return cast


def check_weights(weights: Mapping[str, float], known: Mapping[str, float], dtype) -> dict:
    """Validated weights: ``known`` (the defaults) overridden by ``weights``.

    Raises:
      ValueError: on an unknown name (listing the known ones) or a value that is not a
        finite number >= 0 in ``dtype``.
    """
    weights = dict(weights or {})
    unknown = sorted(set(weights) - set(known))
    if unknown:
        raise ValueError(f"unknown cost weights {unknown}: the task's weights are {sorted(known)}.")
    merged = {**known, **weights}
    return {n: jnp.asarray(check_scalar(f"weight {n}", v, dtype)) for n, v in merged.items()}


def add_terms(
    task: Task,
    terms: Mapping[str, Callable],
    weights: Mapping[str, float],
    *,
    name: str | None = None,
) -> Task:
    """A task with more stage-cost terms: ``task``'s, plus ``terms``.

    Args:
      task: the task to extend (its params must be a NamedTuple with a ``weights`` dict and
        its ``make_params`` must take ``weights=``, as the library's tasks do).
      terms: ``{name: fn}``, ``fn(params, ref_k, step) -> scalar`` (see
        :class:`mppi_jax.types.Task`'s ``stage_cost``), pure and jittable.
      weights: the default weight of each new term.
      name: the new task's name (default ``task.name + "+" + the term names``).

    Returns:
      The new task; its ``make_params(weights=...)`` takes the new terms' weights too.

    Raises:
      ValueError: if a term has no default weight, or its name is already a weight of the
        task.
    """
    terms, weights = dict(terms), dict(weights)
    if set(terms) != set(weights):
        raise ValueError(
            f"add_terms: terms {sorted(terms)} and weights {sorted(weights)} must name the "
            "same terms (one default weight each)."
        )

    def stage_cost(params, ref, step):
        out = dict(task.stage_cost(params, ref, step))
        for n, fn in terms.items():
            out[n] = fn(params, ref, step)
        return out

    def make_params(*, weights=None, **kw):
        given = dict(weights or {})
        own = {n: given.pop(n) for n in list(given) if n in terms}
        params = task.make_params(weights=given, **kw)
        clash = sorted(set(terms) & set(params.weights))
        if clash:
            raise ValueError(f"add_terms: {clash} are already cost terms of {task.name!r}.")
        dtype = next(iter(params.weights.values())).dtype
        extra = check_weights(own, defaults, dtype)
        return params._replace(weights={**params.weights, **extra})

    defaults = {n: float(v) for n, v in weights.items()}
    for n, v in defaults.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"add_terms: default weight {n}={v!r} must be finite and >= 0.")
    label = name or f"{task.name}+{'+'.join(terms)}"
    return task._replace(name=label, stage_cost=stage_cost, make_params=make_params)
