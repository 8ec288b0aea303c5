"""Desired trajectories alpha_d(t) = [x_d, y_d, z_d, l_d] and the Property 2 check."""

from hil.trajectory.base import AXES, Trajectory, TrajectoryError, TrajectorySample
from hil.trajectory.composite import CompositeTrajectory, exp1_t2_trajectory
from hil.trajectory.minsnap import (
    MinSnapTrajectory,
    allocate_segment_times,
    min_snap_coefficients,
)
from hil.trajectory.property2 import Property2Report, check_property2
from hil.trajectory.smooth_step import LogCoshTrajectory, log_cosh

__all__ = [
    "AXES",
    "CompositeTrajectory",
    "LogCoshTrajectory",
    "MinSnapTrajectory",
    "Property2Report",
    "Trajectory",
    "TrajectoryError",
    "TrajectorySample",
    "allocate_segment_times",
    "check_property2",
    "exp1_t2_trajectory",
    "log_cosh",
    "min_snap_coefficients",
]
