"""mppi_jax: whole-body MPPI for legged robots in JAX on MuJoCo MJX.

The layers, bottom up: the robot (:mod:`.robot`), its contact-consistent dynamics
(:mod:`.dynamics`, the poster's Eq 3) and contact quantities (:mod:`.contact`); generic MPPI
(:mod:`.mppi`); cost terms (:mod:`.costs`) and the task seam (:mod:`.types`'s
:class:`Task`, :mod:`.task`); the controller (:mod:`.controller`) and the low-level law
(:mod:`.plant`, Eq 4); models written by others made ready (:mod:`.prepare`);
robot families with their defaults and tasks (:mod:`.robots`);
closed loops (:mod:`.sim`), sweeps (:mod:`.sweep`) and the command line (:mod:`.cli`).
"""

from mppi_jax import costs, fused, memory, mppi, robots, sim, task
from mppi_jax.contact import contact_quantities, support_distance
from mppi_jax.controller import (
    Controller,
    ControllerConfig,
    ControllerParams,
    ControllerState,
    ControlOutput,
    make_controller,
)
from mppi_jax.dynamics import (
    contact_dynamics,
    contact_frame,
    rigid_body_terms,
    static_torques,
    step,
    validate_state,
)
from mppi_jax.plant import PlantParams, eq4, make_plant_params
from mppi_jax.prepare import Prepared, prepare_model
from mppi_jax.robot import MODELS, Robot, load_robot, model_path
from mppi_jax.task import add_terms
from mppi_jax.types import ContactDynamics, Horizon, RigidBodyTerms, State, Step, Task

__version__ = "0.2.0"

__all__ = [
    "MODELS",
    "ContactDynamics",
    "ControlOutput",
    "Controller",
    "ControllerConfig",
    "ControllerParams",
    "ControllerState",
    "Horizon",
    "PlantParams",
    "Prepared",
    "RigidBodyTerms",
    "Robot",
    "State",
    "Step",
    "Task",
    "add_terms",
    "contact_dynamics",
    "contact_frame",
    "contact_quantities",
    "costs",
    "fused",
    "eq4",
    "load_robot",
    "make_controller",
    "make_plant_params",
    "memory",
    "model_path",
    "mppi",
    "prepare_model",
    "rigid_body_terms",
    "robots",
    "sim",
    "static_torques",
    "step",
    "support_distance",
    "task",
    "validate_state",
]
