"""The plant model: parameters, the flat state layout and the dynamics (7)-(9). No I/O here."""

from hil.model.dynamics import (
    cable_tension,
    coriolis_matrix,
    gravity_vector,
    mass_matrix,
    mass_matrix_dot,
    outer_loop_accel,
    payload_jacobian,
    regressor,
    resistance_force,
    total_energy,
)
from hil.model.params import ParamError, PlantParams
from hil.model.state import initial_state, payload_position

__all__ = [
    "ParamError",
    "PlantParams",
    "cable_tension",
    "coriolis_matrix",
    "gravity_vector",
    "initial_state",
    "mass_matrix",
    "mass_matrix_dot",
    "outer_loop_accel",
    "payload_jacobian",
    "payload_position",
    "regressor",
    "resistance_force",
    "total_energy",
]
