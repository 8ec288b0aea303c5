"""What a scenario asks for at a time t: its reference rows, the platform's state and the start
state. Plain numpy (no compiled code), for the simulator, the batch mode, the emulator and the
bench's drivers alike."""

from __future__ import annotations

import numpy as np

from hil.model.state import PLATFORM_SIZE, R_ALPHA, R_ALPHA_DOT, initial_state
from hil.recording.cdr import NS_PER_S
from hil.scenario.loader import Scenario


def reference_rows(traj: object, t: np.ndarray) -> np.ndarray:
    """[alpha_d, alpha_d_dot, alpha_d_ddot] rows at times t."""
    s = traj.sample(t)  # type: ignore[attr-defined]
    return np.hstack([s.pos, s.vel, s.acc])


class ReferenceTable:
    """:func:`reference_rows` of a trajectory at the times ``k * step_ns`` (k >= 0), computed
    :data:`BLOCK_STEPS` at a time.

    The bench's controller asks for the reference at every tick, at bus times on the plant's
    step grid (the emulator stamps its frames and its clock t0 + k h). One vectorised sample of
    a block (1 s at 1 kHz) costs about what a few samples of one time cost (~150 us each, almost
    all numpy's per-call overhead), with the same bits (time ``dt_ns / 1e9`` either way;
    ``tests/sim/test_reference_table.py``), and the table holds one block however long the
    flight. A time off the grid is sampled as asked.
    """

    BLOCK_STEPS = 1000

    def __init__(self, traj: object, step_ns: int) -> None:
        self.traj = traj
        self.step_ns = int(step_ns)
        self.block = -1  # the block whose rows ``rows`` holds
        self.rows = np.empty((0, 0))

    def at(self, dt_ns: int) -> np.ndarray:
        """The row at ``dt_ns`` ns after t = 0 (time ``dt_ns / 1e9`` s), the caller's own copy."""
        k, off = divmod(int(dt_ns), self.step_ns)
        if off or k < 0:
            return reference_rows(self.traj, np.array([dt_ns / NS_PER_S]))[0]
        block, i = divmod(k, self.BLOCK_STEPS)
        if block != self.block:
            first = block * self.BLOCK_STEPS
            steps = np.arange(first, first + self.BLOCK_STEPS, dtype=np.int64)
            self.rows = reference_rows(self.traj, (steps * self.step_ns) / NS_PER_S)
            self.block = block
        return self.rows[i].copy()


def platform_state(scenario: Scenario, t: float, ref_row: np.ndarray) -> np.ndarray:
    """[x_m, y_m, z_m, x_m_dot, y_m_dot] of the platform at time t (NaN without a platform)."""
    pf = scenario.platform
    if not pf.enabled:
        return np.full(PLATFORM_SIZE, np.nan)
    if pf.follow_trajectory:  # under the reference's x, y
        x_d, y_d = ref_row[R_ALPHA], ref_row[R_ALPHA + 1]
        return np.array([x_d, y_d, pf.height, ref_row[R_ALPHA_DOT], ref_row[R_ALPHA_DOT + 1]])
    return np.array([pf.position[0], pf.position[1], pf.height, 0.0, 0.0])


def start_state(scenario: Scenario) -> np.ndarray:
    """Hover on the reference at t = 0 (alpha = alpha_d(0), level, payload hanging still)."""
    ref0 = reference_rows(scenario.trajectory, np.array([0.0]))[0]
    return initial_state(ref0[R_ALPHA : R_ALPHA + 4])
