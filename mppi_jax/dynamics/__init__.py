"""Contact-consistent whole-body dynamics (the seed poster's Eq 3): the numerical core.

Modules, each depending only on those above it (and on :mod:`mppi_jax.types`,
:mod:`mppi_jax.linalg`):

- :mod:`~mppi_jax.dynamics.planar`: closed-form rigid-body terms of planar kinematic trees,
  and the static description of such a tree (:func:`~mppi_jax.dynamics.planar.describe`).
- :mod:`~mppi_jax.dynamics.mjx_terms`: the same terms from MJX, for any model.
- :mod:`~mppi_jax.dynamics.manifold`: quaternions of free and ball joints and the
  integration of positions on their manifold.
- :mod:`~mppi_jax.dynamics.options`: the backend options a robot carries (``Robot.terms``,
  ``Robot.linalg``, ``Robot.jcdot``), validated and resolved at load.
- :mod:`~mppi_jax.dynamics.constrained`: the Eq 3 elimination of the contact wrench,
  integration, statics, and the checked public entry points re-exported here.

:mod:`mppi_jax.robot` imports the first four (at load time it describes the tree, maps the
positions and resolves the options), so none of this package imports :mod:`mppi_jax.robot`
at run time.
"""

from mppi_jax.dynamics.constrained import (
    HELD_DROP_RTOL,
    PINV_RCOND,
    com_and_frames,
    contact_dynamics,
    contact_frame,
    internal_torque,
    rigid_body_terms,
    static_torques,
    step,
    validate_state,
)
from mppi_jax.types import ContactDynamics, RigidBodyTerms, State

__all__ = [
    "PINV_RCOND",
    "HELD_DROP_RTOL",
    "State",
    "RigidBodyTerms",
    "ContactDynamics",
    "rigid_body_terms",
    "contact_dynamics",
    "step",
    "static_torques",
    "internal_torque",
    "contact_frame",
    "com_and_frames",
    "validate_state",
]
