"""mppi_jax: whole-body MPPI for legged robots in JAX on MuJoCo MJX."""

from mppi_jax import cost, mppi
from mppi_jax.contact import ContactQuantities, contact_quantities, support_distance
from mppi_jax.control import pd_feedforward
from mppi_jax.controller import (
    ControllerConfig,
    ControllerParams,
    ControlOutput,
    make_controller,
    planar_base,
)
from mppi_jax.cost import CostWeights
from mppi_jax.dynamics import (
    ContactDynamics,
    RigidBodyTerms,
    State,
    contact_dynamics,
    contact_frame,
    rigid_body_terms,
    static_torques,
    step,
    validate_state,
)
from mppi_jax.robot import MODELS, Robot, load_robot, model_path

__version__ = "0.1.0"

__all__ = [
    "MODELS",
    "ControlOutput",
    "ControllerConfig",
    "ControllerParams",
    "CostWeights",
    "cost",
    "make_controller",
    "mppi",
    "pd_feedforward",
    "planar_base",
    "ContactDynamics",
    "ContactQuantities",
    "RigidBodyTerms",
    "Robot",
    "State",
    "contact_dynamics",
    "contact_frame",
    "contact_quantities",
    "load_robot",
    "model_path",
    "rigid_body_terms",
    "static_torques",
    "step",
    "support_distance",
    "validate_state",
]
