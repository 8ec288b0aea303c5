"""One flight, compiled: the lockstep loop of :func:`hil.sim.simulate` and of every flight of the
batch mode (:func:`hil.sim.batch.fly_batch`), one kernel for both.

:func:`fly` runs scenario -> trajectory -> controller -> plant at fixed step: the compiled plant
step (:func:`hil.model.dynamics.advance_using`, RK4 at the plant rate) between controller ticks
(:func:`hil.control.laws.control_step`, zero-order hold), the motion-capture model of
:mod:`hil.sim.sensors` (frames at the sensor rate, each frame's delay and loss drawn beforehand
(:func:`frame_delays`), the in-order latency queue, seeded noise drawn beforehand in the
generator's order, q from the markers, the filtered difference), the platform and its
follower (:func:`hil.sim.reference.platform_state`), Algorithm 1
(:func:`hil.sim.release.release_condition`) and the events and stop rules of
:class:`hil.sim.flight.FlightMonitor`. It records the full row of :data:`ROW_COLUMNS` at the
record rate (or the columns ``rec_cols`` of it) and logs events as rows of ``evlog``.

A flight can be flown in blocks: the loop state lives in the arrays ``LI`` / ``LF`` (layouts
below) and :func:`fly` returns after the first plant interval that reaches ``stop_at`` (or when
the event log is nearly full), so that Python can hand rows to a sink, report progress and drain
the log between blocks; called again it continues where it stopped, to the bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from drivers.px4.mapping import Px4Mapping
from hil.control import laws
from hil.frames_jit import q_from_markers
from hil.model import dynamics as dyn
from hil.model import rotors
from hil.model.state import C_F as CMD_F
from hil.model.state import C_TAU as CMD_TAU
from hil.model.state import (
    COMMAND_SIZE,
    ESTIMATES_SIZE,
    IL,
    IL_DOT,
    IP_PAYLOAD,
    IQDOT,
    IQW,
    ITHX,
    ITHY,
    IV_PAYLOAD,
    IV_PLATFORM,
    IX,
    MEASUREMENT_SIZE,
    PAYLOAD_FREE,
    PAYLOAD_MODE,
    PAYLOAD_ON_CABLE,
    PLATFORM_SIZE,
    R_ALPHA,
    R_ALPHA_DOT,
    STATE_SIZE,
)
from hil.recording.messages import Event
from hil.recording.schema import (
    CONTROL_COLUMNS,
    ESTIMATE_COLUMNS,
    MEASUREMENT_COLUMNS,
    PLATFORM_COLUMNS,
    STATE_COLUMNS,
)
from hil.scenario.loader import Scenario
from hil.sim import sensors
from hil.sim.flight import DIVERGENCE_ERROR_M, SLACK_TOLERANCE_S, SWING_LIMIT_RAD, RunStatus
from hil.sim.sensors import filtered_rate

# Per-flight configuration vector CFG (C_LATENCY for the record: the loop takes each frame's
# delay from its f_delay argument, frame_delays).
C_LATENCY, C_NOISE, C_TAU = 0, 1, 2
C_PLAT_ON, C_FOLLOW, C_PLAT_X, C_PLAT_Y, C_PLAT_H, C_SIZE_X, C_SIZE_Y = 3, 4, 5, 6, 7, 8, 9
C_REL_ON, C_DR, C_SWING_DEG, C_SWING_RAD, C_REL_SPEED, C_EARLIEST = 10, 11, 12, 13, 14, 15
C_ROT = 16  # the rotor vector (hil.model.rotors.R_*) the flight starts with
C_SIZE = C_ROT + rotors.R_SIZE

# The recorded row: t, the truth (state and tension), control output, estimates, the last
# motion-capture frame taken, the platform.
ROW_COLUMNS: tuple[str, ...] = (
    "t", *STATE_COLUMNS, *CONTROL_COLUMNS, *ESTIMATE_COLUMNS, *MEASUREMENT_COLUMNS,
    *PLATFORM_COLUMNS,
)  # fmt: skip
ROW_T = 0
ROW_STATE = 1
ROW_TENSION = ROW_STATE + STATE_SIZE
ROW_CTRL = ROW_TENSION + 1
ROW_EST = ROW_CTRL + len(CONTROL_COLUMNS)
ROW_MEAS = ROW_EST + ESTIMATES_SIZE
ROW_PLAT = ROW_MEAS + len(MEASUREMENT_COLUMNS)
ROW_SIZE = ROW_PLAT + PLATFORM_SIZE
assert len(ROW_COLUMNS) == ROW_SIZE

# Event kinds (the counts' order) and the event log's rows [kind, t, values (6)].
K_KINDS = (
    "release", "touchdown_platform", "touchdown_ground", "end_stop", "cable_slack", "stop",
    "winch_limit", "rotor_saturation", "frame_dropped",
)  # fmt: skip
K_REL, K_TDP, K_TDG, K_END, K_SLACK, K_STOP, K_WINCH, K_ROTSAT, K_DROP = range(9)
K_SIZE = 9
EV_KIND, EV_T, EV_VALUES = 0, 1, 2
EV_WIDTH = 8
# no loop iteration logs more (frame dropped, release, rotor saturation, touchdown, winch, end
# stop, slack, stop)
EV_PER_STEP = 8

# Stop codes (LI[LI_CODE]): 0 none, then the stop rules of FlightMonitor in its order.
STOP_NONFINITE, STOP_SLACK, STOP_SWING, STOP_QUAD_GROUND, STOP_CONTACT, STOP_DIVERGED = range(1, 7)

# Loop state LI (integers) and LF (floats) carried between calls of :func:`fly`.
LI_STARTED, LI_STEP, LI_TICK, LI_NREC, LI_FHEAD, LI_FTAIL, LI_EST_HAS = range(7)
LI_END_STOP_SEEN, LI_CODE, LI_NEV, LI_DONE = 7, 8, 9, 10
LI_SIZE = 11
LF_EST_T, LF_T_TICK, LF_SLACK_SINCE, LF_TENSION = 0, 1, 2, 3
LF_EST_Q = 4  # q from the markers of the last frame delivered (6)
LF_EST_QD = 10  # its filtered rate (6)
LF_LAST_PAY = 16  # payload marker of the last frame delivered (3)
LF_CMD = 19  # the plant command held (COMMAND_SIZE)
LF_PLAT_TICK = LF_CMD + COMMAND_SIZE  # the platform's position at the last tick (3)
LF_OUT = LF_PLAT_TICK + 3  # the last control output (laws.O_SIZE)
LF_ROT = LF_OUT + laws.O_SIZE  # the rotor vector as the flight has got it (rotors.R_SIZE)
LF_SIZE = LF_ROT + rotors.R_SIZE


# The sensor model's rate filter step (hil.sim.sensors.filtered_rate), compiled for the kernel.
filtered_rate_compiled = numba.njit(cache=True, error_model="numpy")(filtered_rate)


@numba.njit(cache=True, error_model="numpy")
def _norm3(v):  # pragma: no cover - compiled
    # np.linalg.norm of a 3-vector is sqrt(dot(v, v)) through BLAS, as here (same bits)
    return math.sqrt(np.dot(v, v))


@numba.njit(cache=True, error_model="numpy")
def _log(
    evlog, LI, counts, first_only, kind, t, v0, v1=np.nan, v2=np.nan, v3=np.nan, v4=np.nan,
    v5=np.nan,
):  # pragma: no cover - compiled  # fmt: skip
    """Count an event of ``kind`` and log it (all of them, or the first of each kind)."""
    n = LI[LI_NEV]
    if (not first_only or counts[kind] == 0) and n < evlog.shape[0]:
        row = evlog[n]
        row[EV_KIND], row[EV_T] = kind, t
        row[2], row[3], row[4], row[5], row[6], row[7] = v0, v1, v2, v3, v4, v5
        LI[LI_NEV] = n + 1
    counts[kind] += 1


@numba.njit(cache=True, error_model="numpy")
def _record(rows, k, rec_cols, row, t, x, tension, out, S, meas, refs_rec, cfg):  # pragma: no cover
    """Row k of the recording: :data:`ROW_COLUMNS` (the columns ``rec_cols`` of it). The truth is
    :func:`hil.sim.flight.truth_row`'s (no cable geometry nor tension once released), the
    platform :func:`hil.sim.reference.platform_state`'s at the record instant."""
    row[ROW_T] = t
    for j in range(STATE_SIZE):
        row[ROW_STATE + j] = x[j]
    if x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE:
        row[ROW_TENSION] = tension
    else:
        row[ROW_TENSION] = np.nan
        for j in range(IL, ITHY + 1):
            row[ROW_STATE + j] = np.nan
        for j in range(IL_DOT, IQW):
            row[ROW_STATE + j] = np.nan
    for j in range(laws.O_SIZE):
        row[ROW_CTRL + j] = out[j]
    for j in range(ESTIMATES_SIZE):
        row[ROW_EST + j] = S[laws.S_OMEGA_HAT + j]
    for j in range(6):
        row[ROW_MEAS + j] = meas[j]
    ref = refs_rec[k]
    if cfg[C_PLAT_ON] <= 0.5:
        for j in range(PLATFORM_SIZE):
            row[ROW_PLAT + j] = np.nan
    elif cfg[C_FOLLOW] > 0.5:
        row[ROW_PLAT], row[ROW_PLAT + 1], row[ROW_PLAT + 2] = (
            ref[R_ALPHA], ref[R_ALPHA + 1], cfg[C_PLAT_H],
        )  # fmt: skip
        row[ROW_PLAT + 3], row[ROW_PLAT + 4] = ref[R_ALPHA_DOT], ref[R_ALPHA_DOT + 1]
    else:
        row[ROW_PLAT], row[ROW_PLAT + 1], row[ROW_PLAT + 2] = (
            cfg[C_PLAT_X], cfg[C_PLAT_Y], cfg[C_PLAT_H],
        )  # fmt: skip
        row[ROW_PLAT + 3], row[ROW_PLAT + 4] = 0.0, 0.0
    for j in range(rec_cols.shape[0]):
        rows[k, j] = row[rec_cols[j]]


@numba.njit(cache=True, error_model="numpy")
def fly(
    x, P, G, S, refs_ctrl, refs_rec, env, impulses, gusts, wind, cfg, Z, f_delay,
    h, n_steps_total, spt, spr, spf, stop_at, first_only, rec_cols, rows,
    fq, f_arrive, LI, LF, evlog, counts,
):  # pragma: no cover - compiled  # fmt: skip
    """Fly (on) one flight of :func:`hil.sim.simulate` until it ends or a plant interval reaches
    step ``stop_at`` (module doc); returns whether it ended (also in ``LI[LI_DONE]``).

    Frame k (captured at step k * spf) has the noise ``Z[k]`` and the delay ``f_delay[k]`` (s;
    NaN: lost, not queued, counted as ``frame_dropped``); the queue ``fq`` / ``f_arrive`` holds
    the frames taken, in capture order, each arriving at the later of its own arrival and the
    previous one's (an in-order stream)."""
    n_rec = refs_rec.shape[0]
    sensor = spf > 0
    noise = cfg[C_NOISE]
    tau = cfg[C_TAU]
    plat_on = cfg[C_PLAT_ON] > 0.5
    est_q = LF[LF_EST_Q : LF_EST_Q + 6]
    est_qd = LF[LF_EST_QD : LF_EST_QD + 6]
    last_pay = LF[LF_LAST_PAY : LF_LAST_PAY + 3]
    cmd = LF[LF_CMD : LF_CMD + COMMAND_SIZE]
    plat_tick = LF[LF_PLAT_TICK : LF_PLAT_TICK + 3]
    out = LF[LF_OUT : LF_OUT + laws.O_SIZE]
    R = LF[LF_ROT : LF_ROT + rotors.R_SIZE]
    rot_on = R[rotors.R_ON] > 0.5
    rot_work = np.empty((rotors.ROTOR_WORK_ROWS, 4))
    if LI[LI_STARTED] == 0:
        LI[:] = 0
        LF[:] = 0.0
        LF[LF_SLACK_SINCE] = np.nan
        LF[LF_TENSION] = np.nan
        last_pay[:] = np.nan
        R[:] = cfg[C_ROT : C_ROT + rotors.R_SIZE]
        rot_on = R[rotors.R_ON] > 0.5
        LI[LI_STARTED] = 1
    step = LI[LI_STEP]
    tick = LI[LI_TICK]
    n_recorded = LI[LI_NREC]
    f_head = LI[LI_FHEAD]
    f_tail = LI[LI_FTAIL]
    est_has = LI[LI_EST_HAS] != 0
    end_stop_seen = LI[LI_END_STOP_SEEN] != 0
    est_t = LF[LF_EST_T]
    t_tick = LF[LF_T_TICK]
    slack_since = LF[LF_SLACK_SINCE]
    tension = LF[LF_TENSION]
    y = np.empty(laws.Y_SIZE)
    pf = np.empty(PLATFORM_SIZE)
    v_rel = np.empty(3)
    row = np.empty(ROW_SIZE)
    meas = np.full(6, np.nan)
    work = np.empty((dyn.ADVANCE_WORK_ROWS, STATE_SIZE))
    code = 0
    done = False
    while True:
        t = step * h
        if sensor and step % spf == 0:
            frame = step // spf
            if math.isnan(f_delay[frame]):  # lost on its way: an event the first time, a count
                _log(evlog, LI, counts, True, K_DROP, t, float(frame))
            else:
                for j in range(3):
                    fq[f_tail, j] = x[IX + j]
                    fq[f_tail, 3 + j] = x[IP_PAYLOAD + j]
                if noise != 0.0:
                    for j in range(6):
                        fq[f_tail, j] += 0.0 + noise * Z[frame, j]
                arrive = t + f_delay[frame]
                if f_tail > 0 and f_arrive[f_tail - 1] > arrive:
                    arrive = f_arrive[f_tail - 1]  # in order: not before the frame ahead of it
                f_arrive[f_tail] = arrive
                f_tail += 1
        if step % spt == 0 and step < n_steps_total:
            # --- controller tick -------------------------------------------------------------
            if sensor:
                while f_head < f_tail and f_arrive[f_head] <= t + 1e-12:
                    # q from the markers, qdot by the filtered difference (hil.sim.sensors)
                    q_new = q_from_markers(fq[f_head, 0:3], fq[f_head, 3:6])
                    t_frame = f_arrive[f_head]
                    if est_has and t_frame > est_t:
                        dt = t_frame - est_t
                        est_qd[:] = filtered_rate_compiled(est_qd, q_new, est_q, dt, tau)
                    est_q[:] = q_new
                    est_has = True
                    est_t = t_frame
                    for j in range(3):
                        last_pay[j] = fq[f_head, 3 + j]
                    f_head += 1
                if est_has:
                    for j in range(6):
                        y[IX + j] = est_q[j]
                        y[IQDOT + j] = est_qd[j]
                else:
                    for j in range(IQW):
                        y[j] = x[j]
                for j in range(IQW, MEASUREMENT_SIZE):
                    y[j] = x[j]
            else:
                for j in range(MEASUREMENT_SIZE):
                    y[j] = x[j]
            ref = refs_ctrl[tick]
            if not plat_on:
                for j in range(PLATFORM_SIZE):
                    pf[j] = np.nan
            elif cfg[C_FOLLOW] > 0.5:  # under the reference's x, y
                pf[0], pf[1], pf[2] = ref[R_ALPHA], ref[R_ALPHA + 1], cfg[C_PLAT_H]
                pf[IV_PLATFORM], pf[IV_PLATFORM + 1] = ref[R_ALPHA_DOT], ref[R_ALPHA_DOT + 1]
            else:
                pf[0], pf[1], pf[2] = cfg[C_PLAT_X], cfg[C_PLAT_Y], cfg[C_PLAT_H]
                pf[IV_PLATFORM], pf[IV_PLATFORM + 1] = 0.0, 0.0
            if cfg[C_REL_ON] > 0.5 and x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE and t >= cfg[C_EARLIEST]:
                if sensor:
                    p0, p1, p2 = last_pay[0], last_pay[1], last_pay[2]
                else:
                    p0, p1, p2 = x[IP_PAYLOAD], x[IP_PAYLOAD + 1], x[IP_PAYLOAD + 2]
                v_rel[0] = x[IV_PAYLOAD] - pf[IV_PLATFORM]
                v_rel[1] = x[IV_PAYLOAD + 1] - pf[IV_PLATFORM + 1]
                v_rel[2] = x[IV_PAYLOAD + 2] - 0.0
                # Algorithm 1 with the optional refusals (hil.sim.release.release_condition)
                dz = p2 - pf[2]
                ok = 0.0 < dz <= cfg[C_DR]
                if ok:
                    ok = (
                        abs(p0 - pf[0]) < 0.5 * cfg[C_SIZE_X]
                        and abs(p1 - pf[1]) < 0.5 * cfg[C_SIZE_Y]
                    )
                if ok and cfg[C_SWING_DEG] > 0:
                    if max(abs(x[ITHX]), abs(x[ITHY])) > cfg[C_SWING_RAD]:
                        ok = False
                if ok and cfg[C_REL_SPEED] > 0:
                    if _norm3(v_rel) > cfg[C_REL_SPEED]:
                        ok = False
                if ok:
                    x[PAYLOAD_MODE] = PAYLOAD_FREE
                    S[laws.S_RELEASED] = 1.0
                    _log(evlog, LI, counts, first_only, K_REL, t, p0, p1, p2, pf[0], pf[1], pf[2])
            laws.control_step(y, ref, G, S, out)
            for j in range(COMMAND_SIZE):
                cmd[j] = out[j]
            if rot_on:  # what the PX4 driver sends of it (hil.model.rotors.hold)
                dyn.rotor_hold(R, out[CMD_F], out[CMD_TAU], out[CMD_TAU + 1], out[CMD_TAU + 2])
            for j in range(3):
                env[dyn.E_PLAT + j] = pf[j]
            env[dyn.E_PLAT_V] = pf[IV_PLATFORM] if plat_on else 0.0
            env[dyn.E_PLAT_V + 1] = pf[IV_PLATFORM + 1] if plat_on else 0.0
            if not plat_on:
                for j in range(3):
                    env[dyn.E_PLAT + j] = 0.0
            for j in range(3):
                plat_tick[j] = env[dyn.E_PLAT + j]
            t_tick = t
            tick += 1
        if step % spr == 0:
            k = step // spr
            if k < n_rec:
                if sensor and f_tail > 0:  # the last frame taken
                    for j in range(6):
                        meas[j] = fq[f_tail - 1, j]
                t_k = k * (spr * h)
                _record(rows, k, rec_cols, row, t_k, x, tension, out, S, meas, refs_rec, cfg)
                n_recorded = k + 1
        if step >= n_steps_total:
            done = True
            break
        # advance to the next controller tick, record instant or motion-capture frame
        nxt = min(
            (step // spt + 1) * spt,
            (step // spr + 1) * spr,
            n_steps_total,
        )
        if sensor:
            nxt = min(nxt, (step // spf + 1) * spf)
        # the plant step moves the platform from its position at the start of each call: a call
        # that starts between ticks (a motion-capture frame) starts where it has got to
        for j in range(2):
            env[dyn.E_PLAT + j] = plat_tick[j] + env[dyn.E_PLAT_V + j] * (t - t_tick)
        flags, tension, td = dyn.advance_rotors_using(
            x, cmd, P, env, h, nxt - step, t, impulses, gusts, wind, work, R, rot_work
        )
        step = nxt
        t = step * h
        ref_now = refs_rec[min(step // spr, n_rec - 1)]
        # --- FlightMonitor.after_step ---------------------------------------------------------
        if flags & (dyn.FLAG_TOUCHDOWN_PLATFORM | dyn.FLAG_TOUCHDOWN_GROUND):
            kind = K_TDP if flags & dyn.FLAG_TOUCHDOWN_PLATFORM else K_TDG
            _log(evlog, LI, counts, first_only, kind, t, td[0], td[1], td[2], td[3], td[4])
        if flags & dyn.FLAG_ROTOR_SATURATION:  # an event the first time, then a count per interval
            _log(evlog, LI, counts, True, K_ROTSAT, t, R[rotors.R_U])
        if flags & dyn.FLAG_WINCH_LIMIT:
            # an event the first time, then a count per interval that reached it
            _log(evlog, LI, counts, True, K_WINCH, t, x[IL_DOT])
        if flags & dyn.FLAG_END_STOP and not end_stop_seen:
            end_stop_seen = True
            _log(evlog, LI, counts, first_only, K_END, t, x[IL])
        if flags & dyn.FLAG_SLACK:
            if math.isnan(slack_since):
                slack_since = t
                _log(evlog, LI, counts, first_only, K_SLACK, t, tension)
        else:
            slack_since = np.nan
        swing = max(abs(x[ITHX]), abs(x[ITHY]))
        if flags & dyn.FLAG_NONFINITE:
            code = STOP_NONFINITE
        elif not math.isnan(slack_since) and t - slack_since > SLACK_TOLERANCE_S:
            code = STOP_SLACK
        elif x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE and swing > SWING_LIMIT_RAD:
            code = STOP_SWING
        elif flags & dyn.FLAG_QUAD_GROUND:
            code = STOP_QUAD_GROUND
        elif flags & dyn.FLAG_CONTACT_ATTACHED:
            code = STOP_CONTACT
        else:
            e_max = abs(x[IX] - ref_now[R_ALPHA])
            for j in range(1, 3):
                e = abs(x[IX + j] - ref_now[R_ALPHA + j])
                if e > e_max or math.isnan(e):
                    e_max = e
            if e_max > DIVERGENCE_ERROR_M:
                code = STOP_DIVERGED
        if code != 0:
            _log(evlog, LI, counts, first_only, K_STOP, t, code)
            k = step // spr
            if step % spr and k + 1 < n_rec:
                k += 1
            if k < n_rec:
                if sensor and f_tail > 0:  # the last frame taken
                    for j in range(6):
                        meas[j] = fq[f_tail - 1, j]
                _record(rows, k, rec_cols, row, t, x, tension, out, S, meas, refs_rec, cfg)
                n_recorded = k + 1
            done = True
            break
        if step >= stop_at or (not first_only and LI[LI_NEV] > evlog.shape[0] - EV_PER_STEP):
            break  # a block's end (the log of the first events of each kind never fills)
    LI[LI_STEP] = step
    LI[LI_TICK] = tick
    LI[LI_NREC] = n_recorded
    LI[LI_FHEAD] = f_head
    LI[LI_FTAIL] = f_tail
    LI[LI_EST_HAS] = 1 if est_has else 0
    LI[LI_END_STOP_SEEN] = 1 if end_stop_seen else 0
    LI[LI_CODE] = code
    LI[LI_DONE] = 1 if done else 0
    LF[LF_EST_T] = est_t
    LF[LF_T_TICK] = t_tick
    LF[LF_SLACK_SINCE] = slack_since
    LF[LF_TENSION] = tension
    return done


# --- the per-flight inputs, from a scenario -----------------------------------------------------


def flight_config(sc: Scenario) -> np.ndarray:
    """The CFG vector of scenario ``sc``: sensor, platform, release and rotor values."""
    c = np.zeros(C_SIZE)
    se, pl, rl = sc.sensor, sc.platform, sc.release
    c[C_LATENCY], c[C_NOISE], c[C_TAU] = se.latency_s, se.noise_std_m, se.rate_filter_s
    c[C_PLAT_ON], c[C_FOLLOW] = float(pl.enabled), float(pl.follow_trajectory)
    c[C_PLAT_X], c[C_PLAT_Y], c[C_PLAT_H] = pl.position[0], pl.position[1], pl.height
    c[C_SIZE_X], c[C_SIZE_Y] = pl.size
    c[C_REL_ON], c[C_DR] = float(rl.enabled), rl.d_r
    c[C_SWING_DEG], c[C_SWING_RAD] = rl.max_swing_deg, math.radians(rl.max_swing_deg)
    c[C_REL_SPEED], c[C_EARLIEST] = rl.max_relative_speed, rl.earliest_s
    mapping = Px4Mapping.from_params(sc.plant, sc.px4)  # the PX4 driver's
    c[C_ROT : C_ROT + rotors.R_SIZE] = sc.rotors.pack(
        mapping.G_s,
        mapping.u_h,
        mapping.k_f,
        mapping.k_o / mapping.fre,
        mapping.max_rate,
        sc.plant.J,
    )
    return c


def frame_delays(sc: Scenario, n_frames: int, seed: int) -> np.ndarray:
    """The ``f_delay`` argument of :func:`fly` for scenario ``sc`` flown with ``seed``: each of
    its ``n_frames`` motion-capture frames' delay (s), NaN for a lost frame
    (:func:`hil.sim.sensors.frame_delays`; all ``latency_s`` with the feed's jitter, loss and
    network values 0). The draws come from the generator of
    ``SeedSequence(seed, spawn_key=(1,))``, not the noise's (``default_rng(seed)``)."""
    se = sc.sensor
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))
    return sensors.frame_delays(
        n_frames, se.latency_s, se.jitter_s, se.network_latency_s, se.network_jitter_s,
        se.dropout, rng,
    )  # fmt: skip


def flight_env(sc: Scenario) -> np.ndarray:
    """The plant's env vector at the start: ground height and the platform's footprint."""
    env = np.zeros(dyn.E_SIZE)
    env[dyn.E_GROUND_Z] = sc.ground_z
    if sc.platform.enabled:
        env[dyn.E_PLAT_HALF] = 0.5 * sc.platform.size[0]
        env[dyn.E_PLAT_HALF + 1] = 0.5 * sc.platform.size[1]
    return env


# Stop codes' (status, reason) as FlightMonitor words them (COMPLETE: the caller's "ran ... s").
STOPS: tuple[tuple[RunStatus, str], ...] = (
    (RunStatus.COMPLETE, ""),
    (RunStatus.DIVERGED, "state became non-finite"),
    (RunStatus.CABLE_SLACK, f"cable slack for more than {SLACK_TOLERANCE_S} s"),
    (RunStatus.LIMIT, f"swing beyond {math.degrees(SWING_LIMIT_RAD):.0f} deg"),
    (RunStatus.GROUND_CONTACT, "quadrotor reached the ground"),
    (RunStatus.GROUND_CONTACT, "payload hit a surface while on the cable"),
    (RunStatus.DIVERGED, f"tracking error beyond {DIVERGENCE_ERROR_M} m"),
)


def event_of(row: np.ndarray) -> Event:
    """The event of a log row, worded as :class:`hil.sim.flight.FlightMonitor` words it."""
    kind = K_KINDS[int(row[EV_KIND])]
    t = float(row[EV_T])
    v = [float(a) for a in row[EV_VALUES:]]
    if kind == "release":
        return Event(t, kind, "Algorithm 1 condition met", tuple(v))
    if kind in ("touchdown_platform", "touchdown_ground"):
        speed = float(np.linalg.norm(row[EV_VALUES + 2 : EV_VALUES + 5]))
        detail = f"offset ({v[0]:+.3f}, {v[1]:+.3f}) m, speed {speed:.2f} m/s"
        return Event(t, kind, detail, tuple(v[0:5]))
    if kind == "rotor_saturation":
        return Event(t, kind, f"a motor at 0 or full thrust, throttle {v[0]:.3f}", (v[0],))
    if kind == "winch_limit":
        return Event(t, kind, f"winch at its supply limit, l_dot {v[0]:+.3f} m/s", (v[0],))
    if kind == "frame_dropped":
        detail = f"motion-capture frame {v[0]:.0f} lost on its way (never delivered)"
        return Event(t, kind, detail, (v[0],))
    if kind == "end_stop":
        return Event(t, kind, f"spool end stop at l = {v[0]:.3f} m", (v[0],))
    if kind == "cable_slack":
        return Event(t, kind, f"tension {v[0]:.3f} N", (v[0],))
    status, reason = STOPS[int(row[EV_VALUES])]  # the stop event's value is its stop code
    return Event(t, kind, f"{status.value}: {reason}")
