"""The dynamics' backend options, which a :class:`mppi_jax.robot.Robot` carries as static fields.

Each is a Python string on the robot, so it is part of every jit cache key the robot is (a
robot with other options compiles anew), never a module global read at trace time:

- ``terms``: where ``M``, ``h``, ``Jc``, ``Jcdot qd`` and the contact frames come from:
  ``"planar"``, the closed forms of :mod:`mppi_jax.dynamics.planar` (planar trees only), or
  ``"mjx"``, :mod:`mppi_jax.dynamics.mjx_terms` (any model). ``"auto"`` (the default of
  :func:`mppi_jax.load_robot`) picks ``"planar"`` where the model qualifies. Same quantities
  to rounding (``tests/test_planar.py``).
- ``linalg``: how the small solves of Eq 3 run: ``"unrolled"``, Cholesky written out entry
  by entry (:mod:`mppi_jax.linalg`, which XLA fuses over the batch), or ``"lapack"``,
  ``jax.scipy.linalg`` (one LAPACK call per matrix on a CPU). Same algorithm, same results to
  rounding.
- ``jcdot``: how the MJX path gets ``Jcdot qd``: ``"analytic"`` (MJX's ``jac_dot``) or
  ``"jvp"`` (see :mod:`mppi_jax.dynamics.mjx_terms`). Unused by the closed forms.

The benchmarks compare them (``benchmarks/bench_mppi.py``).
"""

from __future__ import annotations

import warnings

import mujoco

from mppi_jax.dynamics import mjx_terms, planar

__all__ = ["TERMS", "LINALG", "JCDOT", "resolve_options"]

#: Accepted values of ``terms`` (``"auto"`` resolves to one of the others at load).
TERMS = ("auto", "planar", "mjx")
#: Accepted values of ``linalg``.
LINALG = ("unrolled", "lapack")
#: Accepted values of ``jcdot``.
JCDOT = ("analytic", "jvp")


def _choose(name: str, value, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}={value!r} is not an option: choose from {choices}.")
    return value


def resolve_options(
    m: mujoco.MjModel,
    contact_sites: tuple[int, ...],
    terms: str,
    linalg: str,
    jcdot: str,
    name: str = "the model",
) -> tuple[str, str, str, planar.PlanarTree | None]:
    """Validates the backend options and resolves ``"auto"`` and unavailable choices.

    Args:
      m: the MuJoCo model.
      contact_sites: site ids of the contact frames.
      terms: ``"auto"``, ``"planar"`` or ``"mjx"``.
      linalg: ``"unrolled"`` or ``"lapack"``.
      jcdot: ``"analytic"`` or ``"jvp"``; ``"analytic"`` falls back to ``"jvp"``, with a
        warning that gives the reason, where this MJX lacks its ``jac_dot``.
      name: the model's name, for messages.

    Returns:
      ``(terms, linalg, jcdot, planar_tree)``: ``terms`` is ``"planar"`` or ``"mjx"``, and
      ``planar_tree`` the model's :class:`mppi_jax.dynamics.planar.PlanarTree` where ``terms``
      is ``"planar"``, else None.

    Raises:
      ValueError: on a value not among the choices (the message names them), or
        ``terms="planar"`` for a model that is not a planar tree (the message says why not).
    """
    _choose("terms", terms, TERMS)
    _choose("linalg", linalg, LINALG)
    _choose("jcdot", jcdot, JCDOT)
    if jcdot == "analytic" and mjx_terms.ANALYTIC_JCDOT_MISSING:
        warnings.warn(
            f"jcdot='analytic' is unavailable: {mjx_terms.ANALYTIC_JCDOT_MISSING}; "
            "using jcdot='jvp' (exact too, slower).",
            stacklevel=3,
        )
        jcdot = "jvp"
    tree = None
    if terms in ("auto", "planar"):
        why = planar.why_not_planar(m, contact_sites)
        if why and terms == "planar":
            raise ValueError(
                f"terms='planar': {name} is not a planar tree ({'; '.join(why)}); "
                "use terms='mjx' or 'auto'."
            )
        terms = "mjx" if why else "planar"
        if terms == "planar":
            tree = planar.describe(m, contact_sites)
    return terms, linalg, jcdot, tree
