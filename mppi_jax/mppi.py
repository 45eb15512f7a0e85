r"""A generic, pure-functional MPPI (model predictive path integral) optimizer.

This module knows nothing about robots: the user supplies a rollout function that maps an
initial state and one control sequence to per-step costs. The API follows optax: pure
functions over an explicit :class:`MPPIState`, with the static configuration
(:class:`MPPIConfig`, a frozen, hashable dataclass of Python values) kept apart from the
traced parameters (:class:`MPPIParams`, a NamedTuple of arrays: changing their values never
recompiles a jitted step).

One MPPI iteration with ``N`` samples, horizon ``T`` and ``nu`` controls::

    eps_n  ~ N(0, diag(sigma^2))                        (T, nu) per sample
    u_n    = clip(U + eps_n, u_min, u_max)              the rolled-out controls
    eps_n <- u_n - U                                    effective noise, respects the limits
    c_n    = rollout_fn(x0, u_n)                        (T,) per-step costs

and then, with ``weighting="trajectory"`` (the standard MPPI of Williams et al. 2017)::

    S_n   = sum_k c_{n,k} + gamma * lambda * sum_k U_k^T Sigma^-1 eps_{n,k}
    w_n   = exp(-(S_n - min_m S_m) / lambda) / sum_m (...)          (N,)
    delta = sum_n w_n eps_n                                         (T, nu)

or, with ``weighting="per_step"`` (the seed poster's Eq 1, ``lambda = 1``, no control cost)::

    S_{n,k}  = sum_{j <= k} c_{n,j}          (the poster's S~_{n,k+1}: cost up to step k+1)
    w_{k,n}  = exp(-(S_{n,k} - min_m S_{m,k})) / sum_m (...)        (T, N)
    delta_k  = sum_n w_{k,n} eps_{n,k}                              (nu,)

The new mean is ``clip(U + delta, u_min, u_max)``, or, with an optax ``optimizer``, the
result of applying ``optimizer.update(-delta, ...)`` to ``U`` (``-delta`` plays the role of a
gradient, so ``optax.sgd(1.0)`` reproduces the plain update). Samples whose total cost is not
finite (NaN or inf) get weight exactly 0; if no sample is finite the mean (and the optimizer
state) is left unchanged.

The module is long (about 740 lines, 300 of them docstrings) because it is one algorithm
with its whole contract: two weightings, the optional optax update, the split over devices,
and the validation that names every bad value. It imports nothing else of the package.

Units: controls, ``eps``, ``sigma``, ``u_min`` and ``u_max`` are in the units of the
control (N m for joint torques); costs and ``lambda`` are in the (dimensionless) units of the
user's cost.

Example::

    config = MPPIConfig(num_samples=64, horizon=10, nu=3)
    params = make_params(config, sigma=0.5, temperature=0.1, u_min=-20.0, u_max=20.0)
    state = init(config, jnp.zeros(3), jax.random.key(0))
    mppi_step = make_step(config, rollout_fn)   # rollout_fn(x0, u (T, nu)) -> (c (T,), aux)
    action, state, info = mppi_step(params, state, x0)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

__all__ = [
    "WEIGHTINGS",
    "MPPIConfig",
    "MPPIParams",
    "MPPIState",
    "MPPIInfo",
    "make_params",
    "init",
    "sample",
    "weights",
    "update",
    "shift",
    "step",
    "make_step",
]

#: The allowed values of :attr:`MPPIConfig.weighting`.
WEIGHTINGS = ("trajectory", "per_step")

#: The allowed values of :attr:`MPPIConfig.temperature_scale`.
TEMPERATURE_SCALES = ("absolute", "relative")


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(
            f"{name}={value!r} ({type(value).__name__}) is not an int: pass a positive Python "
            f"int, e.g. {name}=8."
        )
    if value <= 0:
        raise ValueError(f"{name}={value!r} must be positive: pass an int >= 1.")
    return int(value)


@dataclasses.dataclass(frozen=True)
class MPPIConfig:
    """Static configuration of the optimizer (hashable: pass it as a static jit argument).

    Changing any field changes the compiled program. Two configs compare equal (and share a
    compiled step) when their fields are equal; optax transformations compare by the
    identity of their functions, so reuse one ``optimizer`` object to share compilations.

    Attributes:
      num_samples: number of sampled control sequences ``N`` (>= 1).
      horizon: number of control steps ``T`` (>= 1).
      nu: control dimension (>= 1).
      weighting: ``"trajectory"`` (standard MPPI: one weight per sample from its total cost,
        tunable temperature ``lambda``, optional control cost of Williams et al. 2017) or
        ``"per_step"`` (the seed poster's variant: for each step ``k`` the weights come from
        the cost accumulated up to and including step ``k``; ``lambda = 1``, no control cost).
      optimizer: optional ``optax.GradientTransformation`` applied to the mean update: it
        receives ``-delta`` as the "gradient" (``delta = sum_n w_n eps_n``, shape
        ``(T, nu)``) and the mean as the params, so ``optax.sgd(1.0)`` reproduces the plain
        update, ``optax.chain(optax.clip(c), optax.sgd(1.0))`` limits each element of the
        step to ``c``, and ``optax.sgd(lr, momentum=beta)`` smooths it over iterations.
        ``None``: plain ``U <- clip(U + delta, u_min, u_max)``.
      shift_opt_state: when :func:`step` shifts the mean forward by one control step (warm
        start), also shift every optimizer-state leaf of shape ``(T, nu)`` (e.g. a momentum
        trace, Adam's moments) the same way, so that it stays aligned in time with the mean.
        Other leaves (counters, ...) are left as they are. No effect without an optimizer.
      temperature_scale: ``"absolute"``: ``lambda`` is in cost units. ``"relative"``: the
        effective temperature is ``lambda * (median_n S_n - min_n S_n)``, so ``lambda`` is
        dimensionless and the weights keep the same spread as the cost scale changes during
        a task (a far goal gives costs of thousands, a reached one of ones). Only
        "trajectory" uses it.
      sample_mesh: optional ``jax.sharding.Mesh``: the ``N`` rollouts are split over the
        devices along its first axis (``shard_map``; ``N`` must be a multiple of that axis's
        size), and the weights and the update reduce across them. The samples and the
        result are the same as on one device (to rounding); only where the rollouts run
        changes. ``None``: wherever the step runs.
      shift_fraction: how far :func:`step`'s warm start advances the mean per call, in
        control steps (1: drop the first step; ``1 / k`` where a step of the sequence lasts
        ``k`` calls: the sequence is advanced by linear interpolation between its steps).
      zero_samples: how many of the ``N`` samples are the zero control sequence (clipped
        into the limits) instead of the mean plus noise (0: none, the standard sampler).
        The warm-started mean is a sum of noisy updates and can drift where every sample
        around it costs more than no control at all; a zero sample among them lets the
        weights pull the mean back (its weight is large exactly when it is the best).

    Raises:
      ValueError: if ``num_samples``, ``horizon`` or ``nu`` is not a positive int (bools are
        rejected), ``weighting`` is not in :data:`WEIGHTINGS`, ``optimizer`` has no callable
        ``init``/``update`` or is not hashable, ``shift_opt_state`` is not a bool, or
        ``sample_mesh`` is not a Mesh whose first axis divides ``num_samples``.
    """

    num_samples: int = 100
    horizon: int = 5
    nu: int = 3
    weighting: str = "trajectory"
    optimizer: optax.GradientTransformation | None = None
    shift_opt_state: bool = True
    temperature_scale: str = "absolute"
    sample_mesh: jax.sharding.Mesh | None = None
    shift_fraction: float = 1.0
    zero_samples: int = 0

    def __post_init__(self):
        for name in ("num_samples", "horizon", "nu"):
            object.__setattr__(self, name, _positive_int(name, getattr(self, name)))
        if not isinstance(self.weighting, str) or self.weighting not in WEIGHTINGS:
            raise ValueError(
                f"weighting={self.weighting!r} is not supported: use one of {list(WEIGHTINGS)}."
            )
        opt = self.optimizer
        if opt is not None:
            if not (
                callable(getattr(opt, "init", None)) and callable(getattr(opt, "update", None))
            ):
                raise ValueError(
                    f"optimizer={opt!r} is not an optax.GradientTransformation: pass e.g. "
                    f"optax.sgd(1.0), or None for the plain update."
                )
            try:
                hash(opt)
            except TypeError as err:
                raise ValueError(
                    f"optimizer={opt!r} is not hashable, so the config cannot be a static jit "
                    f"argument: pass an optax.GradientTransformation (a NamedTuple of functions)."
                ) from err
        if self.temperature_scale not in TEMPERATURE_SCALES:
            raise ValueError(
                f"temperature_scale={self.temperature_scale!r} is not supported: use one of "
                f"{list(TEMPERATURE_SCALES)}."
            )
        if not isinstance(self.shift_opt_state, (bool, np.bool_)):
            raise ValueError(
                f"shift_opt_state={self.shift_opt_state!r} is not a bool: pass True or False."
            )
        object.__setattr__(self, "shift_opt_state", bool(self.shift_opt_state))
        f = self.shift_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 < f <= 1:
            raise ValueError(
                f"shift_fraction={f!r} must be a number in (0, 1]: the part of a control "
                f"step the warm start advances per call (1: a whole step)."
            )
        object.__setattr__(self, "shift_fraction", float(f))
        z = self.zero_samples
        if (
            isinstance(z, bool)
            or not isinstance(z, (int, np.integer))
            or not 0 <= z < self.num_samples
        ):
            raise ValueError(
                f"zero_samples={z!r} must be an int from 0 to num_samples - 1 "
                f"({self.num_samples - 1}): how many samples are the zero control."
            )
        object.__setattr__(self, "zero_samples", int(z))
        mesh = self.sample_mesh
        if mesh is not None:
            if not isinstance(mesh, jax.sharding.Mesh):
                raise ValueError(
                    f"sample_mesh={mesh!r} is not a jax.sharding.Mesh: pass e.g. "
                    f"jax.sharding.Mesh(jax.devices(), ('samples',)), or None."
                )
            k = mesh.shape[mesh.axis_names[0]]
            if self.num_samples % k:
                raise ValueError(
                    f"num_samples={self.num_samples} is not a multiple of the {k} devices of "
                    f"sample_mesh's axis {mesh.axis_names[0]!r}: use e.g. "
                    f"{-(-self.num_samples // k) * k} samples."
                )


class MPPIParams(NamedTuple):
    """Traced parameters: changing their values does not recompile a jitted step.

    Build with :func:`make_params`, which broadcasts and validates them.

    Attributes:
      sigma: noise standard deviation, ``(nu,)`` (a scalar also works) > 0, units of the
        control (e.g. N m).
      temperature: ``lambda`` > 0, scalar, units of the cost. Ignored (``lambda = 1``) for
        ``weighting="per_step"``.
      control_cost: ``gamma`` >= 0, scalar: weight of the Williams et al. 2017 term
        ``gamma * lambda * sum_k U_k^T Sigma^-1 eps_k``, ``Sigma = diag(sigma^2)``. Used only
        by ``weighting="trajectory"``.
      u_min: lower control limit, ``(nu,)``, may be ``-inf``.
      u_max: upper control limit, ``(nu,)``, may be ``+inf``.
    """

    sigma: jax.Array
    temperature: jax.Array
    control_cost: jax.Array
    u_min: jax.Array
    u_max: jax.Array


class MPPIState(NamedTuple):
    """Optimizer state, threaded through :func:`step`.

    Attributes:
      mean: mean control sequence ``U``, ``(T, nu)``, units of the control.
      key: PRNG key (split once per :func:`step`).
      opt_state: state of ``config.optimizer``; ``()`` when it is ``None``.
    """

    mean: jax.Array
    key: jax.Array
    opt_state: optax.OptState


class MPPIInfo(NamedTuple):
    """Diagnostics of one :func:`step`.

    Attributes:
      costs: ``(N,)`` total cost of each sample, the one its weight came from ("trajectory":
        sum of the step costs plus the control-cost term; "per_step": the full-horizon
        cumulative cost). Non-finite values are reported as they came.
      weights: ``(N,)`` for "trajectory", ``(T, N)`` for "per_step"; each row sums to 1,
        or is all 0 when no sample is finite.
      ess: effective sample size ``1 / sum_n w_n^2`` in ``[1, N]`` ("per_step": mean over
        the steps ``k``); 0 when no sample is finite.
      best_cost: minimum of ``costs`` over the finite samples (``+inf`` if none).
      mean_cost: mean of ``costs`` over the finite samples (``+inf`` if none).
      aux: whatever ``rollout_fn`` returned as aux, batched over the samples (leading axis
        ``N``).
      finite_fraction: fraction of the samples whose total cost was finite, in ``[0, 1]``.
    """

    costs: jax.Array
    weights: jax.Array
    ess: jax.Array
    best_cost: jax.Array
    mean_cost: jax.Array
    aux: Any
    finite_fraction: jax.Array


# ----------------------------------------------------------------------------- helpers


def _concrete(x) -> np.ndarray | None:
    """``np.asarray(x)``, or ``None`` if ``x`` is traced (then no value check is possible)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _float_array(name: str, x, shape: tuple[int, ...], hint: str) -> jax.Array:
    """Broadcasts ``x`` to ``shape`` as a (not weakly typed) array of the default float dtype.

    A fixed dtype keeps the jit signature of :class:`MPPIParams` the same whether it was
    built from Python floats, NumPy arrays or jax arrays (no recompilation).
    """
    x = jnp.asarray(x, dtype=float)  # float32, or float64 with jax_enable_x64
    try:
        return jnp.broadcast_to(x, shape)
    except ValueError as err:
        raise ValueError(f"{name} has shape {x.shape}; it must be {hint}.") from err


def _check_config(config: MPPIConfig) -> None:
    if not isinstance(config, MPPIConfig):
        raise ValueError(f"config={config!r} is not an MPPIConfig: build one with MPPIConfig(...).")


def _check_shape(name: str, x, shape: tuple[int, ...], fix: str) -> None:
    if jnp.shape(x) != shape:
        raise ValueError(f"{name} has shape {jnp.shape(x)}; expected {shape}: {fix}.")


def _clip(x: jax.Array, params: MPPIParams) -> jax.Array:
    return jnp.clip(x, jnp.asarray(params.u_min, x.dtype), jnp.asarray(params.u_max, x.dtype))


def _shift_array(x: jax.Array, fill: jax.Array | None, fraction: float = 1.0) -> jax.Array:
    last = x[-1:] if fill is None else fill[None].astype(x.dtype)
    nxt = jnp.concatenate([x[1:], last], axis=0)
    if fraction == 1.0:
        return nxt
    # A step of the sequence spans 1 / fraction calls: advance by the linear interpolation.
    return (1.0 - fraction) * x + fraction * nxt


def _masked_softmin(S: jax.Array, finite: jax.Array, lam) -> jax.Array:
    """``softmax(-(S - min S) / lam)`` over the last axis, exactly 0 where ``~finite``.

    Rows with no finite entry give all-zero weights (not NaN, not uniform).
    """
    S_safe = jnp.where(finite, S, 0.0)
    S_min = jnp.min(jnp.where(finite, S, jnp.inf), axis=-1, keepdims=True)
    S_min = jnp.where(jnp.isfinite(S_min), S_min, 0.0)
    z = jnp.where(finite, -(S_safe - S_min) / lam, -jnp.inf)
    w = jnp.exp(z)
    total = jnp.sum(w, axis=-1, keepdims=True)  # >= 1 when a row has a finite entry
    return w / jnp.where(total > 0, total, 1.0)


def _control_cost(params: MPPIParams, mean: jax.Array, eps: jax.Array) -> jax.Array:
    """``gamma * lambda * sum_k mean_k^T Sigma^-1 eps_{n,k}`` for each sample, ``(N,)``."""
    inv_var = 1.0 / jnp.square(jnp.asarray(params.sigma, eps.dtype))
    quad = jnp.einsum("tu,ntu->n", mean * inv_var, eps)
    # Exactly 0 when gamma is 0, even where sigma^2 underflows and quad is not finite.
    gamma = params.control_cost
    return jnp.where(gamma > 0, gamma * params.temperature * quad, 0.0)


def _weights(config: MPPIConfig, params: MPPIParams, step_costs, extra_cost=None):
    """Weights, total costs and the finite mask ``(N,)``; ``extra_cost`` (N,) adds to S_n."""
    N, T = config.num_samples, config.horizon
    _check_shape(
        "step_costs",
        step_costs,
        (N, T),
        "pass the per-step cost of each sample, (num_samples, "
        "horizon), with any terminal cost added into the last step",
    )
    step_costs = jnp.asarray(step_costs)
    if not jnp.issubdtype(step_costs.dtype, jnp.floating):
        step_costs = step_costs.astype(float)
    if config.weighting == "trajectory":
        total = jnp.sum(step_costs, axis=1)
        if extra_cost is not None:
            total = total + extra_cost
        finite = jnp.isfinite(total)
        lam = params.temperature
        if config.temperature_scale == "relative":
            spread = jnp.nanmedian(jnp.where(finite, total, jnp.nan)) - jnp.min(
                jnp.where(finite, total, jnp.inf)
            )
            lam = lam * jnp.where(jnp.isfinite(spread) & (spread > 0), spread, 1.0)
        w = _masked_softmin(total, finite, lam)
    else:  # "per_step"
        cum = jnp.cumsum(step_costs, axis=1)  # (N, T): cost up to and including step k
        total = cum[:, -1]
        finite = jnp.isfinite(total)  # a sample is dropped at every k if any step is bad
        w = _masked_softmin(cum.T, finite[None, :], 1.0)  # (T, N)
    return w, total, finite


def _ess(w: jax.Array) -> jax.Array:
    s2 = jnp.sum(jnp.square(w), axis=-1)
    ess = jnp.where(s2 > 0, 1.0 / jnp.where(s2 > 0, s2, 1.0), 0.0)
    return jnp.mean(ess)


# ----------------------------------------------------------------------------- public API


def make_params(
    config: MPPIConfig,
    sigma=0.05,
    temperature=1.0,
    control_cost=0.0,
    u_min=-math.inf,
    u_max=math.inf,
) -> MPPIParams:
    """Builds validated :class:`MPPIParams`.

    Values are checked only when concrete (not when ``make_params`` is called under a jax
    transformation).

    Args:
      config: the static configuration (gives ``nu``).
      sigma: noise standard deviation, scalar or ``(nu,)``, finite and > 0 [control units].
      temperature: ``lambda``, scalar, finite and > 0 [cost units]. Ignored by "per_step".
      control_cost: ``gamma``, scalar, finite and >= 0. Used only by "trajectory".
      u_min: lower control limit, scalar or ``(nu,)``, may be ``-inf`` [control units].
      u_max: upper control limit, scalar or ``(nu,)``, may be ``+inf``; ``u_min < u_max``.

    Returns:
      :class:`MPPIParams` with ``sigma``, ``u_min``, ``u_max`` of shape ``(nu,)`` and scalar
      ``temperature`` and ``control_cost``, in the default float dtype.

    Raises:
      ValueError: on a shape that does not broadcast, or a concrete value out of range
        (the message names the value).
    """
    _check_config(config)
    nu = config.nu
    vec = f"a scalar or ({nu},)"
    p = MPPIParams(
        sigma=_float_array("sigma", sigma, (nu,), vec),
        temperature=_float_array("temperature", temperature, (), "a scalar"),
        control_cost=_float_array("control_cost", control_cost, (), "a scalar"),
        u_min=_float_array("u_min", u_min, (nu,), vec),
        u_max=_float_array("u_max", u_max, (nu,), vec),
    )

    s = _concrete(p.sigma)
    if s is not None and not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"sigma={s.tolist()} must be finite and > 0 (the noise std).")
    lam = _concrete(p.temperature)
    if lam is not None and not (np.isfinite(lam) and lam > 0):
        raise ValueError(f"temperature={lam.item()} must be finite and > 0 (lambda).")
    gam = _concrete(p.control_cost)
    if gam is not None and not (np.isfinite(gam) and gam >= 0):
        raise ValueError(f"control_cost={gam.item()} must be finite and >= 0 (0 disables it).")
    lo, hi = _concrete(p.u_min), _concrete(p.u_max)
    if lo is not None and hi is not None:
        bad = np.flatnonzero(~(lo < hi))
        if bad.size:
            raise ValueError(
                f"u_min={lo.tolist()} must be < u_max={hi.tolist()} elementwise (failing at "
                f"indices {bad.tolist()}); use -inf/inf for an unbounded control."
            )
    return p


def init(config: MPPIConfig, mean, key: jax.Array) -> MPPIState:
    """Creates the initial :class:`MPPIState`.

    Args:
      config: the static configuration.
      mean: initial mean control, ``(nu,)`` (repeated over the horizon) or ``(T, nu)``
        [control units]. Integer arrays are cast to the default float dtype.
      key: a PRNG key, e.g. ``jax.random.key(0)`` (or a legacy ``jax.random.PRNGKey``).

    Returns:
      The state, with ``mean`` of shape ``(T, nu)`` and ``opt_state`` from
      ``config.optimizer.init(mean)`` (``()`` without optimizer).

    Raises:
      ValueError: if ``mean`` has another shape or (when concrete) a non-finite entry, or
        ``key`` is not a PRNG key.
    """
    _check_config(config)
    T, nu = config.horizon, config.nu
    mean = jnp.asarray(mean)
    if mean.shape == (nu,):
        mean = jnp.broadcast_to(mean, (T, nu))
    elif mean.shape != (T, nu):
        raise ValueError(
            f"mean has shape {mean.shape}; expected ({nu},) (repeated over the horizon) or "
            f"({T}, {nu}) for horizon={T}, nu={nu}."
        )
    # A floating dtype as given (integers: the default float), never weakly typed.
    mean = jnp.asarray(
        mean, dtype=mean.dtype if jnp.issubdtype(mean.dtype, jnp.floating) else float
    )
    m = _concrete(mean)
    if m is not None:
        bad = np.argwhere(~np.isfinite(m))
        if bad.size:
            raise ValueError(
                f"mean has non-finite entries at (step, control) {bad.tolist()} "
                f"({m[tuple(bad.T)].tolist()}): pass a finite initial mean."
            )
    k = jnp.asarray(key)
    is_typed = jnp.issubdtype(k.dtype, jax.dtypes.prng_key)
    if not (is_typed or (k.dtype == jnp.uint32 and k.ndim == 1)):
        raise ValueError(
            f"key={key!r} is not a PRNG key: pass e.g. jax.random.key(0), not a plain int."
        )
    key = k
    opt_state = () if config.optimizer is None else config.optimizer.init(mean)
    return MPPIState(mean=mean, key=key, opt_state=opt_state)


def sample(
    config: MPPIConfig, params: MPPIParams, mean: jax.Array, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Samples ``N`` noisy control sequences around ``mean``, within the limits.

    Args:
      config: the static configuration.
      params: the traced parameters (``sigma``, ``u_min``, ``u_max`` are used).
      mean: mean control sequence, ``(T, nu)`` [control units].
      key: PRNG key (consumed).

    Returns:
      ``(eps, controls)``, both ``(N, T, nu)`` in the dtype of ``mean``:
      ``controls = clip(mean + sigma * z, u_min, u_max)`` with ``z ~ N(0, I)`` (the first
      ``config.zero_samples`` of them ``clip(0, u_min, u_max)`` instead), and the effective
      noise ``eps = controls - mean`` (so the update respects the limits).

    Raises:
      ValueError: if ``mean`` is not ``(T, nu)``.
    """
    _check_config(config)
    N, T, nu = config.num_samples, config.horizon, config.nu
    _check_shape("mean", mean, (T, nu), "pass the (horizon, nu) mean control sequence")
    mean = jnp.asarray(mean)
    z = jax.random.normal(key, (N, T, nu), dtype=mean.dtype)
    controls = _clip(mean + jnp.asarray(params.sigma, mean.dtype) * z, params)
    if config.zero_samples:
        first = (jnp.arange(N) < config.zero_samples)[:, None, None]
        controls = jnp.where(first, _clip(jnp.zeros_like(mean), params)[None], controls)
    return controls - mean, controls


def weights(
    config: MPPIConfig, params: MPPIParams, step_costs: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Path-integral weights from per-step costs (no control-cost term: see :func:`update`).

    "trajectory": ``S_n = sum_k c_{n,k}``, ``w = softmax(-(S - min S) / lambda)``.
    "per_step": ``S_{n,k} = sum_{j<=k} c_{n,j}``, ``w_k = softmax_n(-(S_{:,k} - min S_{:,k}))``.

    A sample whose total cost is NaN or inf gets weight exactly 0 (at every step for
    "per_step"); if no sample is finite, all weights are 0.

    Args:
      config: the static configuration.
      params: the traced parameters (``temperature`` is used by "trajectory").
      step_costs: ``(N, T)`` running cost ``c_{n,k}`` of each sample and step (add any
        terminal cost into the last step).

    Returns:
      ``(weights, total_costs)``: weights ``(N,)`` ("trajectory") or ``(T, N)``
      ("per_step"), each row summing to 1; ``total_costs`` ``(N,)``, the full-horizon sum
      ``sum_k c_{n,k}`` (non-finite values kept).

    Raises:
      ValueError: if ``step_costs`` is not ``(N, T)``.
    """
    _check_config(config)
    w, total, _ = _weights(config, params, step_costs)
    return w, total


def update(
    config: MPPIConfig,
    params: MPPIParams,
    state: MPPIState,
    eps: jax.Array,
    step_costs: jax.Array,
) -> tuple[jax.Array, optax.OptState, jax.Array, jax.Array]:
    """Updates the mean from sampled noise and costs (the poster's Eq 1).

    For "trajectory" the control-cost term ``gamma * lambda * sum_k U_k^T Sigma^-1
    eps_{n,k}`` (``Sigma = diag(sigma^2)``, ``U = state.mean``) is added to each ``S_n``
    before weighting. Then ``delta = sum_n w_n eps_n`` ("trajectory") or
    ``delta_k = sum_n w_{k,n} eps_{n,k}`` ("per_step"), shape ``(T, nu)``.

    Without optimizer: ``new_mean = clip(U + delta, u_min, u_max)``. With one, ``-delta``
    is treated as a gradient: ``updates, opt_state = optimizer.update(-delta, opt_state, U)``
    and ``new_mean = clip(optax.apply_updates(U, updates), u_min, u_max)``; thus
    ``optax.sgd(1.0)`` gives the plain update. If no sample has a finite cost, the mean and
    the optimizer state are returned unchanged.

    Args:
      config: the static configuration.
      params: the traced parameters.
      state: the current state (``mean`` ``(T, nu)`` and ``opt_state`` are used; ``key`` is
        not).
      eps: ``(N, T, nu)`` effective noise of the rolled-out samples, ``controls - mean``
        (as returned by :func:`sample`) [control units].
      step_costs: ``(N, T)`` per-step costs of those samples.

    Returns:
      ``(new_mean, new_opt_state, weights, total_costs)``: ``new_mean`` ``(T, nu)``;
      weights as in :func:`weights`; ``total_costs`` ``(N,)`` the costs the weights came
      from (for "trajectory" including the control-cost term).

    Raises:
      ValueError: on a wrong shape of ``state.mean``, ``eps`` or ``step_costs``.
    """
    _check_config(config)
    N, T, nu = config.num_samples, config.horizon, config.nu
    mean = state.mean
    _check_shape("state.mean", mean, (T, nu), "build the state with init(config, ...)")
    _check_shape("eps", eps, (N, T, nu), "pass the eps returned by sample(...)")
    eps = jnp.asarray(eps, mean.dtype)

    if config.weighting == "trajectory":
        w, total, finite = _weights(config, params, step_costs, _control_cost(params, mean, eps))
        delta = jnp.einsum("n,ntu->tu", w.astype(eps.dtype), eps)
    else:
        w, total, finite = _weights(config, params, step_costs)
        delta = jnp.einsum("tn,ntu->tu", w.astype(eps.dtype), eps)

    if config.optimizer is None:
        new_mean, new_opt_state = mean + delta, state.opt_state
    else:
        updates, new_opt_state = config.optimizer.update(-delta, state.opt_state, mean)
        new_mean = optax.apply_updates(mean, updates)
    new_mean = _clip(new_mean, params)

    any_finite = jnp.any(finite)
    new_mean = jnp.where(any_finite, new_mean, mean)
    new_opt_state = jax.tree_util.tree_map(
        lambda new, old: jnp.where(any_finite, new, old), new_opt_state, state.opt_state
    )
    return new_mean, new_opt_state, w, total


def shift(mean: jax.Array, fill: jax.Array | None = None, fraction: float = 1.0) -> jax.Array:
    """Warm start: drops the first control step and appends ``fill`` at the end.

    Args:
      mean: ``(T, nu)`` mean control sequence [control units].
      fill: the control appended as the new last step, scalar or ``(nu,)``; ``None``
        repeats the last step of ``mean``.
      fraction: how far to advance, in steps, in ``(0, 1]``: ``1`` drops the first step;
        less interpolates linearly between the sequence and its whole shift
        (:attr:`MPPIConfig.shift_fraction`).

    Returns:
      The shifted ``(T, nu)`` sequence ``[mean[1], ..., mean[T-1], fill]`` (for
      ``fraction = f < 1``: ``(1 - f) mean + f`` that).

    Raises:
      ValueError: if ``mean`` is not 2-D, ``fill`` does not broadcast to ``(nu,)`` or
        ``fraction`` is outside ``(0, 1]``.
    """
    if isinstance(fraction, bool) or not 0 < fraction <= 1:
        raise ValueError(f"fraction={fraction!r} must be in (0, 1] (1: a whole step).")
    mean = jnp.asarray(mean)
    if mean.ndim != 2:
        raise ValueError(f"mean has shape {mean.shape}; expected (horizon, nu).")
    if fill is not None:
        fill = _float_array("fill", fill, mean.shape[1:], f"a scalar or ({mean.shape[1]},)")
    return _shift_array(mean, fill, float(fraction))


def step(
    config: MPPIConfig,
    params: MPPIParams,
    state: MPPIState,
    rollout_fn: Callable[[Any, jax.Array], tuple[jax.Array, Any]],
    x0: Any,
    *,
    batched: bool = False,
) -> tuple[jax.Array, MPPIState, MPPIInfo]:
    """One MPPI iteration: sample, roll out, reweight, update, shift.

    Jittable as ``jax.jit(step, static_argnames=("config", "rollout_fn"))``; see also
    :func:`make_step`.

    Args:
      config: the static configuration.
      params: the traced parameters.
      state: the current state.
      rollout_fn: ``rollout_fn(x0, controls) -> (step_costs, aux)`` for ONE sample:
        ``controls`` ``(T, nu)``, ``step_costs`` ``(T,)`` (terminal cost added into the last
        step), ``aux`` any pytree. It is vmapped over the ``N`` samples (``x0`` shared).
      x0: the initial state of the rollouts, any pytree (passed unbatched to every sample).
      batched: ``rollout_fn`` already rolls out all samples: it takes ``controls``
        ``(N, T, nu)`` and returns ``(step_costs (N, T), aux)`` (a fused kernel, say); it
        is not vmapped (with ``sample_mesh`` it gets each device's slice of the samples).

    Returns:
      ``(action, new_state, info)``: ``action`` ``(nu,)`` is the first control of the
      updated mean (before shifting); ``new_state`` holds the updated mean shifted by one
      step (last step repeated), the advanced key and the optimizer state (its ``(T, nu)``
      leaves shifted too when ``config.shift_opt_state``); ``info`` is an
      :class:`MPPIInfo`.

    Raises:
      ValueError: if ``rollout_fn`` does not return ``(step_costs (T,), aux)``, or on a
        wrong shape of the state.
    """
    _check_config(config)
    N, T = config.num_samples, config.horizon
    key, sub = jax.random.split(state.key)
    eps, controls = sample(config, params, state.mean, sub)
    out = _batched_rollout(config, rollout_fn, batched)(x0, controls)
    if not (isinstance(out, (tuple, list)) and len(out) == 2):
        raise ValueError(
            f"rollout_fn returned {type(out).__name__}; it must return (step_costs (T,), aux)"
            f" (use None as aux if there is none)."
        )
    step_costs, aux = out
    if jnp.shape(step_costs) != (N, T):
        raise ValueError(
            f"rollout_fn returned step_costs of shape {jnp.shape(step_costs)[1:]} per sample; "
            f"expected ({T},): one running cost per control step, terminal cost in the last."
        )
    new_mean, opt_state, w, total = update(config, params, state, eps, step_costs)

    if config.optimizer is not None and config.shift_opt_state:
        opt_state = jax.tree_util.tree_map(
            lambda x: (
                _shift_array(x, None, config.shift_fraction)
                if jnp.shape(x) == new_mean.shape
                else x
            ),
            opt_state,
        )
    shifted = _shift_array(new_mean, None, config.shift_fraction)
    new_state = MPPIState(mean=shifted, key=key, opt_state=opt_state)

    finite = jnp.isfinite(total)
    n_finite = jnp.sum(finite)
    best = jnp.min(jnp.where(finite, total, jnp.inf))
    mean_cost = jnp.where(
        n_finite > 0, jnp.sum(jnp.where(finite, total, 0.0)) / jnp.maximum(n_finite, 1), jnp.inf
    )
    info = MPPIInfo(
        costs=total,
        weights=w,
        ess=_ess(w),
        best_cost=best,
        mean_cost=mean_cost,
        aux=aux,
        finite_fraction=n_finite / N,
    )
    return new_mean[0], new_state, info


def _batched_rollout(config: MPPIConfig, rollout_fn, is_batched: bool = False):
    """``rollout_fn`` vmapped over the samples, split over ``config.sample_mesh`` if set."""
    batched = rollout_fn if is_batched else jax.vmap(rollout_fn, in_axes=(None, 0))
    mesh = config.sample_mesh
    if mesh is None:
        return batched
    spec = jax.sharding.PartitionSpec(mesh.axis_names[0])
    # x0 is replicated; each device rolls out its slice of the samples. check_vma is off
    # because a rollout's scan carry starts from the replicated x0 and becomes per-device.
    return jax.shard_map(
        batched,
        mesh=mesh,
        in_specs=(jax.sharding.PartitionSpec(), spec),
        out_specs=spec,
        check_vma=False,
    )


def make_step(
    config: MPPIConfig, rollout_fn: Callable[[Any, jax.Array], tuple[jax.Array, Any]]
) -> Callable[[MPPIParams, MPPIState, Any], tuple[jax.Array, MPPIState, MPPIInfo]]:
    """Jits :func:`step` with the static parts bound.

    Args:
      config: the static configuration.
      rollout_fn: the rollout function, as in :func:`step`.

    Returns:
      ``jitted(params, state, x0) -> (action, new_state, info)``. New values of ``params``,
      ``state`` or ``x0`` with the same shapes and dtypes reuse the compiled program.

    Raises:
      ValueError: if ``config`` is not an :class:`MPPIConfig` or ``rollout_fn`` is not
        callable.
    """
    _check_config(config)
    if not callable(rollout_fn):
        raise ValueError(f"rollout_fn={rollout_fn!r} is not callable.")

    def _step(params: MPPIParams, state: MPPIState, x0: Any):
        return step(config, params, state, rollout_fn, x0)

    return jax.jit(_step)
