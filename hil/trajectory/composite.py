"""alpha_d = [x_d, y_d, z_d, l_d] with x-y from a min-snap curve and z, l from log-cosh steps.

This is the desired trajectory of Exp I-T2 (Section IV-C): min-snap through x-y waypoints, while
the height and the cable length follow the log-cosh steps of Section IV-A.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from hil.trajectory.base import Trajectory, TrajectoryError, TrajectorySample, as_time_array
from hil.trajectory.minsnap import MinSnapTrajectory
from hil.trajectory.smooth_step import LogCoshTrajectory

# Exp I-T2 (Section IV-C).
EXP1_T2_WAYPOINTS_XY = ((0.0, 0.0), (1.0, 1.0), (0.5, 2.0), (1.0, 2.5))
EXP1_T2_P0 = (0.0, 0.0, 1.8, 0.7)
EXP1_T2_PD = (1.0, 2.5, 1.2, 0.9)
EXP1_T2_V_BAR_ZL = (0.24, 0.17)
EXP1_T2_A_BAR_ZL = (0.22, 0.08)
EXP1_T2_ZETA_ZL = (2.0, 2.0)
# The paper gives no timing for the x-y curve. A choice: 0.25 m/s on average, 13 s in all, which
# peaks at 0.37 m/s and 0.33 m/s^2 in x, inside the Exp I-T1 bounds v_bar_x, a_bar_x.
EXP1_T2_MEAN_SPEED = 0.25


class CompositeTrajectory:
    """Stack a 2-axis x-y trajectory and a 2-axis z-l trajectory into alpha_d = [x, y, z, l]."""

    def __init__(self, xy: Trajectory, zl: Trajectory) -> None:
        for name, part in (("xy", xy), ("zl", zl)):
            size = np.asarray(part.final).size
            if size != 2:
                raise TrajectoryError(f"{name}: expected a 2-axis trajectory, got {size} axes")
        self.xy = xy
        self.zl = zl

    @property
    def initial(self) -> np.ndarray:
        """alpha_d(0)."""
        return np.concatenate([self.xy.initial, self.zl.initial])

    @property
    def final(self) -> np.ndarray:
        """p_d = [last x-y waypoint, p_dz, p_dl]."""
        return np.concatenate([self.xy.final, self.zl.final])

    def sample(self, t: ArrayLike) -> TrajectorySample:
        """Position and derivatives up to snap at times t, each of shape (len(t), 4)."""
        t_arr = as_time_array(t)
        a = self.xy.sample(t_arr)
        b = self.zl.sample(t_arr)
        return TrajectorySample(
            pos=np.hstack([a.pos, b.pos]),
            vel=np.hstack([a.vel, b.vel]),
            acc=np.hstack([a.acc, b.acc]),
            jerk=np.hstack([a.jerk, b.jerk]),
            snap=np.hstack([a.snap, b.snap]),
        )

    def settle_time(self, tol: float) -> float:
        """The later of the two parts' settle times."""
        return max(self.xy.settle_time(tol), self.zl.settle_time(tol))


def exp1_t2_trajectory(
    mean_speed: float = EXP1_T2_MEAN_SPEED, t0_xy: float = 0.0
) -> CompositeTrajectory:
    """The Exp I-T2 desired trajectory; the x-y timing (mean_speed, t0_xy) is our choice."""
    xy = MinSnapTrajectory(EXP1_T2_WAYPOINTS_XY, mean_speed=mean_speed, t0=t0_xy)
    zl = LogCoshTrajectory(
        EXP1_T2_P0[2:], EXP1_T2_PD[2:], EXP1_T2_V_BAR_ZL, EXP1_T2_A_BAR_ZL, EXP1_T2_ZETA_ZL
    )
    return CompositeTrajectory(xy, zl)
