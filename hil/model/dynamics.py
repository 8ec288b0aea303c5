"""Plant dynamics: the outer loop (7) derived from the Lagrangian, the inner loop (8)-(9) on SO(3).

Derivation (Section II-A, DESIGN.md §5). With ``u(th) = [Sx*Cy, Sy, -Cx*Cy]`` the payload sits at
``xi_p = xi + l*u`` and ``xi_p_dot = xi_dot + J*eta`` with ``eta = [l_dot, thx_dot, thy_dot]`` and
``J = [u, l*du/dthx, l*du/dthy]``, whose columns are orthogonal with norms 1, l*Cy, l. For point
masses Lagrange's equations read ``sum_k m_k * a_k . d r_k/d q_i = Q_i``, which gives

    (M+m) xi_ddot + m J eta_dot + m Jdot eta = Q_xi - (M+m) g e3                 (xi rows)
    m J^T xi_ddot + m J^T J eta_dot + m J^T Jdot eta = Q_eta - m g J^T e3        (eta rows)

with the generalized forces of the virtual work
``dW = ([f R e3, f_l] + f_c)^T d alpha + f_p^T d xi_p``:
``Q_xi = f R e3 - D_xi (xi_dot - w) + f_p + F_quad``,
``Q_eta = [f_l - d_l l_dot, 0, 0] + J^T (f_p + F_payload)``, ``f_p = -d_p (xi_p_dot - w)``,
where ``w`` is the wind velocity (resistance acts on the air-relative velocity; with no wind this
is exactly the paper's ``f_c = -D_alpha alpha_dot``) and ``F_quad``, ``F_payload`` are external
disturbance forces (Simulation II). Because ``J D^-1 J^T = I`` (D = J^T J), the 6x6 system
``M_c q_ddot = ...`` solves in closed form:

    xi_ddot  = (R1 - J D^-1 R2) / M
    eta_dot  = D^-1 (R2 / m - J^T xi_ddot)

with ``R1 = Q_xi - (M+m) g e3 - m Jdot eta`` and ``R2 = Q_eta - m g J^T e3 - m J^T Jdot eta``.

The printed (1)-(6) and f_r terms carry typos (missing dots on l, a squared second derivative, a
dropped S_y); they are not used. Tests check this against an independent symbolic derivation.

Everything here is pure computation: no I/O. The ``_kernel`` functions are compiled with numba
and work on the flat state of :mod:`hil.model.state` and the packed parameters of
:class:`hil.model.params.PlantParams`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.frames_jit import body_z_axis_world, quat_rate_wxyz
from hil.model import disturbances, rotors
from hil.model.params import (
    P_DOMEGA,
    P_DP,
    P_DX,
    P_J,
    P_LMAX,
    P_LMIN,
    P_M,
    P_W,
    P_g,
    P_m,
    PlantParams,
)
from hil.model.state import (
    C_F,
    C_FL,
    C_TAU,
    IL,
    IL_DOT,
    IOMEGA,
    IP_PAYLOAD,
    IQDOT,
    IQW,
    ITHX,
    ITHY,
    IV_PAYLOAD,
    IX,
    IY,
    IZ,
    PAYLOAD_FREE,
    PAYLOAD_MODE,
    PAYLOAD_ON_CABLE,
    PAYLOAD_ON_GROUND,
    PAYLOAD_ON_PLATFORM,
    STATE_SIZE,
)
from hil.model.winch import (
    W_B,
    W_FC,
    W_ILIM,
    W_ISTALL,
    W_ISTEP,
    W_KT,
    W_MW,
    W_ON,
    W_R,
    W_W0,
    W_WEPS,
    supply_current_bounds,
)

# Step flags reported by ``rk4_step`` (bitmask).
FLAG_SLACK = 1  # cable tension < 0 at the end of the step
FLAG_END_STOP = 2  # the spool sits on an end stop (l_min or l_max)
FLAG_TOUCHDOWN_PLATFORM = 4  # a released payload touched down inside the platform footprint
FLAG_TOUCHDOWN_GROUND = 8  # a released payload touched the ground
FLAG_CONTACT_ATTACHED = 16  # the payload hit the ground or the platform while still on the cable
FLAG_QUAD_GROUND = 32  # the quadrotor reached the ground
FLAG_NONFINITE = 64  # the state is no longer finite
FLAG_WINCH_LIMIT = 128  # the winch model's current sat at the supply's limit (speed or torque)
FLAG_ROTOR_SATURATION = 256  # the rotor model's allocation clipped a motor at 0 or full thrust

END_STOP_RATE_EPS = 1e-9  # |l_dot| below this counts as resting on a spool end stop (m/s)

# Packed environment for one step: platform pose and motion, footprint, ground height, wind,
# external forces on quadrotor and payload.
E_PLAT = 0  # x_m, y_m, z_m (top surface) at the start of the step
E_PLAT_V = 3  # platform velocity x, y, z
E_PLAT_HALF = 6  # half side lengths s_mx/2, s_my/2 (0: no platform)
E_GROUND_Z = 8
E_WIND = 9  # wind velocity (3)
E_FQUAD = 12  # external force on the quadrotor (3), world frame
E_FPAYLOAD = 15  # external force on the payload (3), world frame
# With the winch model on (hil.model.winch): where its current command comes from
E_WINCH_SOURCE = 18  # WINCH_FROM_FORCE (default), WINCH_FROM_CURRENT, WINCH_FORCE_GIVEN
E_WINCH_I = 19  # the current command (A) for WINCH_FROM_CURRENT
E_WINCH_FREE = 20  # 1: the servo's torque is off (no current, the spool runs free)
E_SIZE = 21
WINCH_FROM_FORCE = 0.0  # cmd[C_FL] is the controller's f_l: the driver's Goal Current for it
WINCH_FROM_CURRENT = 1.0  # env[E_WINCH_I] is the servo firmware's current command
WINCH_FORCE_GIVEN = 2.0  # cmd[C_FL] is the servo's force already (an emulated servo's own model)

# Touchdown info written by ``rk4_step`` when a touchdown flag is raised.
TD_DX, TD_DY, TD_VREL = 0, 1, 2  # offset from the platform centre, relative velocity (3)
TD_SIZE = 5


@njit(cache=True, error_model="numpy")
def _outer_accel_kernel(x, F0, F1, F2, f_l, p, env, out):  # pragma: no cover - compiled
    """q_ddot of (7) for the attached payload at q = x[0:6], qdot = x[6:12] (the state's
    layout); also returns the cable tension."""
    M = p[P_M]
    m = p[P_m]
    g = p[P_g]
    m_w = p[P_W + W_MW]  # the winch's inertia on the cable axis (0 without the winch model)
    mm = m + m_w
    dx, dy, dz, dl = p[P_DX], p[P_DX + 1], p[P_DX + 2], p[P_DX + 3]
    dp = p[P_DP]
    wx, wy, wz = env[E_WIND], env[E_WIND + 1], env[E_WIND + 2]
    l = x[IX + 3]
    sx, cx = math.sin(x[IX + 4]), math.cos(x[IX + 4])
    sy, cy = math.sin(x[IX + 5]), math.cos(x[IX + 5])
    ld, tx, ty = x[IQDOT + 3], x[IQDOT + 4], x[IQDOT + 5]
    # u, du/dthx, du/dthy and second derivatives
    u0, u1, u2 = sx * cy, sy, -cx * cy
    a0, a1, a2 = cx * cy, 0.0, sx * cy  # u_x
    b0, b1, b2 = -sx * sy, cy, cx * sy  # u_y
    xx0, xx2 = -sx * cy, cx * cy  # u_xx (middle entry 0)
    xy0, xy2 = -cx * sy, -sx * sy  # u_xy (middle entry 0)
    yy0, yy1, yy2 = -sx * cy, -sy, cx * cy  # u_yy = -u
    # Jdot*eta
    c1 = 2.0 * ld
    jd0 = c1 * (tx * a0 + ty * b0) + l * (tx * tx * xx0 + 2.0 * tx * ty * xy0 + ty * ty * yy0)
    jd1 = c1 * (tx * a1 + ty * b1) + l * (ty * ty * yy1)
    jd2 = c1 * (tx * a2 + ty * b2) + l * (tx * tx * xx2 + 2.0 * tx * ty * xy2 + ty * ty * yy2)
    # payload velocity and its resistance
    vp0 = x[IQDOT + 0] + ld * u0 + l * (tx * a0 + ty * b0)
    vp1 = x[IQDOT + 1] + ld * u1 + l * (tx * a1 + ty * b1)
    vp2 = x[IQDOT + 2] + ld * u2 + l * (tx * a2 + ty * b2)
    fp0 = -dp * (vp0 - wx) + env[E_FPAYLOAD]
    fp1 = -dp * (vp1 - wy) + env[E_FPAYLOAD + 1]
    fp2 = -dp * (vp2 - wz) + env[E_FPAYLOAD + 2]
    # R1 (xi rows) and R2 (eta rows)
    r10 = F0 - dx * (x[IQDOT + 0] - wx) + env[E_FQUAD] + fp0 - m * jd0
    r11 = F1 - dy * (x[IQDOT + 1] - wy) + env[E_FQUAD + 1] + fp1 - m * jd1
    r12 = F2 - dz * (x[IQDOT + 2] - wz) + env[E_FQUAD + 2] + fp2 - (M + m) * g - m * jd2
    # J^T (f_p - m g e3 - m Jdot eta)
    h0 = fp0 - m * jd0
    h1 = fp1 - m * jd1
    h2 = fp2 - m * g - m * jd2
    r20 = f_l - dl * ld + (u0 * h0 + u1 * h1 + u2 * h2)
    r21 = l * (a0 * h0 + a1 * h1 + a2 * h2)
    r22 = l * (b0 * h0 + b1 * h1 + b2 * h2)
    # m J D^-1 R2 = u*R2[0] m/(m+m_w) + u_x*R2[1]/(l Cy^2) + u_y*R2[2]/l, D = diag(m + m_w,
    # m l^2 Cy^2, m l^2); the xi rows' matrix (M+m) I - m^2 J D^-1 J^T is M I + kappa u u^T
    # with kappa = m m_w / (m + m_w) (the columns of J are orthogonal, |u| = 1), inverted by
    # Sherman-Morrison. Without the winch (m_w = 0) it is M I.
    k1 = r21 / (l * cy * cy)
    k2 = r22 / l
    if m_w == 0.0:  # (the same formulas, in the order that keeps earlier results to the bit)
        A0 = (r10 - (u0 * r20 + a0 * k1 + b0 * k2)) / M
        A1 = (r11 - (u1 * r20 + a1 * k1 + b1 * k2)) / M
        A2 = (r12 - (u2 * r20 + a2 * k1 + b2 * k2)) / M
        out[3] = r20 / m - (u0 * A0 + u1 * A1 + u2 * A2)
    else:
        k0 = r20 * m / mm
        s0 = r10 - (u0 * k0 + a0 * k1 + b0 * k2)
        s1 = r11 - (u1 * k0 + a1 * k1 + b1 * k2)
        s2 = r12 - (u2 * k0 + a2 * k1 + b2 * k2)
        kappa = m * m_w / mm
        us = (u0 * s0 + u1 * s1 + u2 * s2) * kappa / (M + kappa)
        A0 = (s0 - us * u0) / M
        A1 = (s1 - us * u1) / M
        A2 = (s2 - us * u2) / M
        out[3] = (r20 - m * (u0 * A0 + u1 * A1 + u2 * A2)) / mm
    out[0] = A0
    out[1] = A1
    out[2] = A2
    out[4] = (r21 / m - l * (a0 * A0 + a1 * A1 + a2 * A2)) / (l * l * cy * cy)
    out[5] = (r22 / m - l * (b0 * A0 + b1 * A1 + b2 * A2)) / (l * l)
    # the cable's tension: what the winch side holds against (its inertia accelerates with l)
    return dl * ld - f_l + m_w * out[3]


@njit(cache=True, error_model="numpy", inline="always")
def _thrust_dir(x):  # pragma: no cover - compiled
    """R e3 of the state's attitude quaternion (:func:`hil.frames.body_z_axis_world`)."""
    return body_z_axis_world(x[IQW], x[IQW + 1], x[IQW + 2], x[IQW + 3])


# the winch's force law (:mod:`hil.model.winch`); its cached machine code does not notice a change
# in supply_current_bounds there: clear the __pycache__ folders after editing it
_supply_current_bounds = njit(cache=True, error_model="numpy")(supply_current_bounds)
# the same for the disturbances' schedule (:mod:`hil.model.disturbances`)
apply_disturbances = njit(cache=True, error_model="numpy", inline="always")(
    disturbances.apply_disturbances
)


@njit(cache=True, error_model="numpy")
def commanded_current(f_l, w, o):  # pragma: no cover - compiled
    """The Goal Current (A) the winch driver sends for the force f_l (N): the current that gives
    f_l at rest, in Goal Current steps, within the Current Limit. ``o`` is the winch block's
    offset in the parameter vector ``w``."""
    i_cmd = -f_l * w[o + W_R] / w[o + W_KT]
    step = w[o + W_ISTEP]
    if step > 0.0:
        i_cmd = step * round(i_cmd / step)
    lim = w[o + W_ILIM]
    return min(max(i_cmd, -lim), lim)


@njit(cache=True, error_model="numpy")
def servo_force(i_cmd, l_dot, driven, w, o):  # pragma: no cover - compiled
    """(f_w, I, saturated): the servo's generalized force on l (N, inertia excluded), its
    current (A) and whether the supply limit cut the current, at cable speed l_dot (m/s) under
    the current command i_cmd (A); ``driven`` 0: torque off (no current)."""
    r = w[o + W_R]
    omega = -l_dot / r  # shaft speed, positive reels in
    current = 0.0
    saturated = False
    if driven != 0.0:
        low, high = _supply_current_bounds(omega, w[o + W_ISTALL], w[o + W_W0])
        current = i_cmd
        if current > high:
            current, saturated = high, True
        elif current < low:
            current, saturated = low, True
    friction = w[o + W_B] * omega + w[o + W_FC] * math.tanh(omega / w[o + W_WEPS])
    return -(w[o + W_KT] * current - friction) / r, current, saturated


@njit(cache=True, error_model="numpy", inline="always")
def cable_force(x, cmd, p, env):  # pragma: no cover - compiled
    """(f_l applied to the cable axis, winch current (A), current at the supply limit): cmd[C_FL]
    itself without the winch model, else the servo's force (:mod:`hil.model.winch`)."""
    if p[P_W + W_ON] == 0.0 or env[E_WINCH_SOURCE] == WINCH_FORCE_GIVEN:
        return cmd[C_FL], np.nan, False
    if env[E_WINCH_SOURCE] == WINCH_FROM_CURRENT:
        i_cmd = env[E_WINCH_I]
    else:
        i_cmd = commanded_current(cmd[C_FL], p, P_W)
    driven = 0.0 if env[E_WINCH_FREE] != 0.0 else 1.0
    return servo_force(i_cmd, x[IQDOT + 3], driven, p, P_W)


@njit(cache=True, error_model="numpy", inline="always")
def _derivative_kernel(x, cmd, p, env, dx_out, accel_tmp):  # pragma: no cover - compiled
    """dx/dt of the full hybrid state for the command cmd = [f, tau_x, tau_y, tau_z, f_l].

    Returns the cable tension (NaN when the payload is not on the cable) and whether an end-stop
    constraint force was active.
    """
    M = p[P_M]
    m = p[P_m]
    g = p[P_g]
    f = cmd[C_F]
    r0, r1, r2 = _thrust_dir(x)
    F0, F1, F2 = f * r0, f * r1, f * r2
    mode = x[PAYLOAD_MODE]
    tension = np.nan
    stop = False
    for i in range(6):
        dx_out[i] = x[IQDOT + i]
    if mode == PAYLOAD_ON_CABLE:
        f_l, _, _ = cable_force(x, cmd, p, env)
        tension = _outer_accel_kernel(x, F0, F1, F2, f_l, p, env, accel_tmp)
        l, ld = x[IL], x[IL_DOT]
        lmin, lmax = p[P_LMIN], p[P_LMAX]
        pushing_out = l >= lmax and ld >= -END_STOP_RATE_EPS and accel_tmp[3] > 0.0
        pushing_in = l <= lmin and ld <= END_STOP_RATE_EPS and accel_tmp[3] < 0.0
        if pushing_out or pushing_in:
            # The end stop adds the force lam on the l row that keeps l_ddot = 0; q_ddot is
            # affine in f_l, so one more evaluation gives the response to a unit force.
            resp = np.empty(6)
            _outer_accel_kernel(x, F0, F1, F2, f_l + 1.0, p, env, resp)
            s = resp[3] - accel_tmp[3]
            lam = -accel_tmp[3] / s
            for i in range(6):
                accel_tmp[i] += lam * (resp[i] - accel_tmp[i])
            tension = tension - lam
            stop = True
        for i in range(6):
            dx_out[6 + i] = accel_tmp[i]
        # payload position and velocity follow q (kept consistent after each step)
        for i in range(3):
            dx_out[IP_PAYLOAD + i] = 0.0
            dx_out[IV_PAYLOAD + i] = 0.0
    else:
        # Quadrotor alone; the winch holds the (now empty) cable, swing angles are frozen.
        w0, w1, w2 = env[E_WIND], env[E_WIND + 1], env[E_WIND + 2]
        dx_out[6] = (F0 - p[P_DX] * (x[IQDOT] - w0) + env[E_FQUAD]) / M
        dx_out[7] = (F1 - p[P_DX + 1] * (x[IQDOT + 1] - w1) + env[E_FQUAD + 1]) / M
        dx_out[8] = (F2 - p[P_DX + 2] * (x[IQDOT + 2] - w2) + env[E_FQUAD + 2]) / M - g
        for i in range(3, 6):
            dx_out[i] = 0.0
            dx_out[6 + i] = 0.0
        if mode == PAYLOAD_FREE:
            dp = p[P_DP]
            for i in range(3):
                v = x[IV_PAYLOAD + i]
                dx_out[IP_PAYLOAD + i] = v
                dx_out[IV_PAYLOAD + i] = (-dp * (v - env[E_WIND + i]) + env[E_FPAYLOAD + i]) / m
            dx_out[IV_PAYLOAD + 2] -= g
        else:  # resting on the platform (moves with it) or on the ground
            for i in range(3):
                dx_out[IP_PAYLOAD + i] = x[IV_PAYLOAD + i]
                dx_out[IV_PAYLOAD + i] = 0.0
    # inner loop (8)-(9): q_dot = 1/2 q (x) [0, Omega];
    # J Omega_dot = tau - Omega x J Omega - D_Omega Omega
    qw, qx, qy, qz = x[IQW], x[IQW + 1], x[IQW + 2], x[IQW + 3]
    ox, oy, oz = x[IOMEGA], x[IOMEGA + 1], x[IOMEGA + 2]
    dx_out[IQW], dx_out[IQW + 1], dx_out[IQW + 2], dx_out[IQW + 3] = quat_rate_wxyz(
        qw, qx, qy, qz, ox, oy, oz
    )
    jx, jy, jz = p[P_J], p[P_J + 1], p[P_J + 2]
    hx, hy, hz = jx * ox, jy * oy, jz * oz
    dx_out[IOMEGA] = (cmd[C_TAU] - (oy * hz - oz * hy) - p[P_DOMEGA] * ox) / jx
    dx_out[IOMEGA + 1] = (cmd[C_TAU + 1] - (oz * hx - ox * hz) - p[P_DOMEGA + 1] * oy) / jy
    dx_out[IOMEGA + 2] = (cmd[C_TAU + 2] - (ox * hy - oy * hx) - p[P_DOMEGA + 2] * oz) / jz
    dx_out[PAYLOAD_MODE] = 0.0
    return tension, stop


@njit(cache=True, error_model="numpy", inline="always")
def _sync_payload(x):  # pragma: no cover - compiled
    """Set the payload position and velocity from q, qdot (payload on the cable)."""
    l = x[IL]
    sx, cx = math.sin(x[ITHX]), math.cos(x[ITHX])
    sy, cy = math.sin(x[ITHY]), math.cos(x[ITHY])
    ld, tx, ty = x[IQDOT + 3], x[IQDOT + 4], x[IQDOT + 5]
    u0, u1, u2 = sx * cy, sy, -cx * cy
    x[IP_PAYLOAD] = x[IX] + l * u0
    x[IP_PAYLOAD + 1] = x[IY] + l * u1
    x[IP_PAYLOAD + 2] = x[IZ] + l * u2
    x[IV_PAYLOAD] = x[IQDOT] + ld * u0 + l * (tx * cx * cy - ty * sx * sy)
    x[IV_PAYLOAD + 1] = x[IQDOT + 1] + ld * u1 + l * (ty * cy)
    x[IV_PAYLOAD + 2] = x[IQDOT + 2] + ld * u2 + l * (tx * sx * cy + ty * cx * sy)


@njit(cache=True, error_model="numpy")
def rk4_step(x, cmd, p, env, h, t_since_tick, td_info, work):  # pragma: no cover - compiled
    """Advance the hybrid state x in place by one RK4 step of length h; return the step flags.

    The quaternion is renormalised after the step so that R stays a rotation; the spool end
    stops clamp l to [l_min, l_max]; a released payload that crosses the platform top inside its
    footprint (or the ground) touches down and ``td_info`` gets the offset and relative velocity.
    ``work`` is a (6, STATE_SIZE) scratch array.
    """
    return _rk4_step(
        x, cmd, p, env, h, t_since_tick, td_info, work[0], work[1], work[2], work[3], work[4],
        work[5, 0:6],
    )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _rk4_step(
    x, cmd, p, env, h, t_since_tick, td_info, k1, k2, k3, k4, xt, tmp
):  # pragma: no cover - compiled
    """:func:`rk4_step` with its scratch rows given (the stages k1..k4, the stage state xt and a
    6-vector), so that a loop of steps makes no array views per step."""
    n = STATE_SIZE
    _derivative_kernel(x, cmd, p, env, k1, tmp)
    for i in range(n):
        xt[i] = x[i] + 0.5 * h * k1[i]
    _derivative_kernel(xt, cmd, p, env, k2, tmp)
    for i in range(n):
        xt[i] = x[i] + 0.5 * h * k2[i]
    _derivative_kernel(xt, cmd, p, env, k3, tmp)
    for i in range(n):
        xt[i] = x[i] + h * k3[i]
    _derivative_kernel(xt, cmd, p, env, k4, tmp)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    # keep R on SO(3)
    nq = math.sqrt(x[IQW] ** 2 + x[IQW + 1] ** 2 + x[IQW + 2] ** 2 + x[IQW + 3] ** 2)
    for i in range(4):
        x[IQW + i] /= nq
    flags = 0
    mode = x[PAYLOAD_MODE]
    t_end = t_since_tick + h
    xm = env[E_PLAT] + env[E_PLAT_V] * t_end
    ym = env[E_PLAT + 1] + env[E_PLAT_V + 1] * t_end
    zm = env[E_PLAT + 2] + env[E_PLAT_V + 2] * t_end
    hx, hy = env[E_PLAT_HALF], env[E_PLAT_HALF + 1]
    ground = env[E_GROUND_Z]
    if mode == PAYLOAD_ON_CABLE:
        lmin, lmax = p[P_LMIN], p[P_LMAX]
        hit = False
        if x[IL] >= lmax:
            x[IL] = lmax
            hit = x[IQDOT + 3] > 0.0
            flags |= FLAG_END_STOP
        elif x[IL] <= lmin:
            x[IL] = lmin
            hit = x[IQDOT + 3] < 0.0
            flags |= FLAG_END_STOP
        if hit:
            # Inelastic stop: the impulse on the l row that zeroes l_dot, applied through the
            # whole inertia, qdot+ = qdot- - l_dot- / (Mc^-1)_ll * Mc^-1 e_l (momentum kept).
            # Mc^-1 e_l is the acceleration response to a unit f_l (q_ddot is affine in f_l).
            a0 = np.empty(6)
            a1 = np.empty(6)
            r0_, r1_, r2_ = _thrust_dir(x)
            f0, f1, f2 = cmd[C_F] * r0_, cmd[C_F] * r1_, cmd[C_F] * r2_
            _outer_accel_kernel(x, f0, f1, f2, cmd[C_FL], p, env, a0)
            _outer_accel_kernel(x, f0, f1, f2, cmd[C_FL] + 1.0, p, env, a1)
            scale = x[IQDOT + 3] / (a1[3] - a0[3])
            for i in range(6):
                x[IQDOT + i] -= scale * (a1[i] - a0[i])
            x[IQDOT + 3] = 0.0
        _sync_payload(x)
        tension = p[P_DX + 3] * x[IQDOT + 3] - cmd[C_FL]
        stop = False
        winch = p[P_W + W_ON] != 0.0
        if winch:
            if cable_force(x, cmd, p, env)[2]:
                flags |= FLAG_WINCH_LIMIT
        if winch or x[IL] >= lmax or x[IL] <= lmin:
            # the winch's force and inertia, or a stop's reaction, add to the tension
            tension, stop = _derivative_kernel(x, cmd, p, env, k1, tmp)
        if tension < 0.0:
            flags |= FLAG_SLACK
        if stop:
            flags |= FLAG_END_STOP
        over_platform = abs(x[IP_PAYLOAD] - xm) < hx and abs(x[IP_PAYLOAD + 1] - ym) < hy
        if x[IP_PAYLOAD + 2] <= ground or (over_platform and x[IP_PAYLOAD + 2] <= zm):
            flags |= FLAG_CONTACT_ATTACHED
    elif mode == PAYLOAD_FREE:
        over_platform = abs(x[IP_PAYLOAD] - xm) < hx and abs(x[IP_PAYLOAD + 1] - ym) < hy
        if over_platform and x[IP_PAYLOAD + 2] <= zm:
            td_info[TD_DX] = x[IP_PAYLOAD] - xm
            td_info[TD_DY] = x[IP_PAYLOAD + 1] - ym
            td_info[TD_VREL] = x[IV_PAYLOAD] - env[E_PLAT_V]
            td_info[TD_VREL + 1] = x[IV_PAYLOAD + 1] - env[E_PLAT_V + 1]
            td_info[TD_VREL + 2] = x[IV_PAYLOAD + 2] - env[E_PLAT_V + 2]
            x[PAYLOAD_MODE] = PAYLOAD_ON_PLATFORM
            x[IP_PAYLOAD + 2] = zm
            for i in range(3):
                x[IV_PAYLOAD + i] = env[E_PLAT_V + i]
            flags |= FLAG_TOUCHDOWN_PLATFORM
        elif x[IP_PAYLOAD + 2] <= ground:
            td_info[TD_DX] = x[IP_PAYLOAD] - xm
            td_info[TD_DY] = x[IP_PAYLOAD + 1] - ym
            for i in range(3):
                td_info[TD_VREL + i] = x[IV_PAYLOAD + i]
                x[IV_PAYLOAD + i] = 0.0
            x[PAYLOAD_MODE] = PAYLOAD_ON_GROUND
            x[IP_PAYLOAD + 2] = ground
            flags |= FLAG_TOUCHDOWN_GROUND
    elif mode == PAYLOAD_ON_PLATFORM:
        for i in range(3):
            x[IV_PAYLOAD + i] = env[E_PLAT_V + i]
        x[IP_PAYLOAD + 2] = zm
    if x[IZ] <= ground:
        flags |= FLAG_QUAD_GROUND
    for i in range(n):
        if not math.isfinite(x[i]):
            flags |= FLAG_NONFINITE
            break
    return flags


# rows of the scratch array of ``advance_using``: RK4's stages (6) and the touchdown records
ADVANCE_WORK_ROWS = 7
_TD_ROW = 6  # work[6, 0:TD_SIZE]: first touchdown of the call; work[6, 8:8+TD_SIZE]: the step's


# The rotor model's steps (hil.model.rotors, plain arithmetic), compiled for the plant step and
# for the bench's PX4 inner loop (hil.emulator.px4.coupling). Inlined into their callers: a call
# of a compiled function that takes fresh slices of the rotor vector pays their reference counts
# (atomic operations), which cost PX4's rate loop 90 ns a step against 22 ns inlined.
_inlined = njit(cache=True, error_model="numpy", inline="always")
rotor_allocate = _inlined(rotors.allocate)
rotor_real_thrusts = _inlined(rotors.real_thrusts)
rotor_lag_step = _inlined(rotors.lag_step)
rotor_wrench = _inlined(rotors.wrench)
rotor_rate_pid_step = _inlined(rotors.rate_pid_step)
rotor_hold = njit(cache=True, error_model="numpy")(rotors.hold)


@njit(cache=True, error_model="numpy", inline="always")
def rotor_substep(R, omega_flu, h, cmd, work):  # pragma: no cover - compiled
    """The rotor model before one plant step of h (s), :mod:`hil.model.rotors`: PX4's rate loop
    (if on) on the held setpoint at the body rates ``omega_flu``, the allocation of the held
    throttle and torque, the motors' targets; ``cmd[0:4]`` gets the wrench (f, tau FLU) of the
    motors' present thrusts, held over the step, and the thrusts then lag towards the targets
    by h. Returns whether a motor saturated. ``work``: rotors.ROTOR_WORK_ROWS x 4 scratch."""
    T_max = R[rotors.R_TMAX]
    tau, omega_frd, demand, target, w = work[0], work[1], work[2], work[3], work[4]
    held = R[rotors.R_HELD : rotors.R_HELD + 3]
    if R[rotors.R_RATE_ON] > 0.5:
        omega_frd[0], omega_frd[1], omega_frd[2] = omega_flu[0], -omega_flu[1], -omega_flu[2]
        rotor_rate_pid_step(
            held, omega_frd, R[rotors.R_RATE_STATE : rotors.R_RATE_STATE + rotors.RATE_STATE_SIZE],
            h, R[rotors.R_KP : rotors.R_KP + 3], R[rotors.R_KI : rotors.R_KI + 3],
            R[rotors.R_KD : rotors.R_KD + 3], R[rotors.R_ILIM : rotors.R_ILIM + 3],
            R[rotors.R_J : rotors.R_J + 3], tau,
        )  # fmt: skip
    else:
        tau[0], tau[1], tau[2] = held[0], held[1], held[2]
    saturated = rotor_allocate(
        rotors.N_ROTORS * T_max * R[rotors.R_U], tau[0], tau[1], tau[2],
        R[rotors.R_BINV : rotors.R_BINV + 16].reshape((4, 4)), T_max, demand,
    )  # fmt: skip
    rotor_real_thrusts(demand, T_max, R[rotors.R_CURVE], R[rotors.R_PX4FAC], target)
    T = R[rotors.R_T : rotors.R_T + 4]
    if R[rotors.R_SPUN] == 0.0:  # spun up before the flight: the motors start at their target
        T[:] = target
        R[rotors.R_SPUN] = 1.0
    rotor_wrench(T, R[rotors.R_B : rotors.R_B + 16].reshape((4, 4)), w)
    cmd[C_F] = w[0]
    cmd[C_TAU], cmd[C_TAU + 1], cmd[C_TAU + 2] = w[1], -w[2], -w[3]  # FRD -> FLU
    rotor_lag_step(T, target, h, R[rotors.R_TAU])
    return saturated


@njit(cache=True, error_model="numpy")
def advance(x, cmd, p, env, h, n_steps, t0, impulses, gusts, wind):  # pragma: no cover - compiled
    """Advance x by n_steps RK4 steps from time t0 under a constant command (zero-order hold).

    The disturbances (impulse and gust tables, constant wind) are evaluated at the start of each
    plant step. Returns the OR of the step flags, the tension at the end (NaN off the cable) and
    the touchdown info of the first touchdown in the interval (NaN when none).
    """
    work = np.empty((ADVANCE_WORK_ROWS, STATE_SIZE))
    return advance_using(x, cmd, p, env, h, n_steps, t0, impulses, gusts, wind, work)


@njit(cache=True, error_model="numpy")
def advance_using(x, cmd, p, env, h, n_steps, t0, impulses, gusts, wind, work):  # pragma: no cover
    """:func:`advance` with the caller's scratch ``work`` (ADVANCE_WORK_ROWS, STATE_SIZE), so
    that a loop calling it allocates nothing; the touchdown info returned is a view into it."""
    no_rotors = np.zeros(1)  # R[R_ON] = 0
    return advance_rotors_using(
        x, cmd, p, env, h, n_steps, t0, impulses, gusts, wind, work, no_rotors, work[0:0]
    )


@njit(cache=True, error_model="numpy")
def advance_rotors_using(
    x, cmd, p, env, h, n_steps, t0, impulses, gusts, wind, work, R, rotor_work,
):  # pragma: no cover - compiled  # fmt: skip
    """:func:`advance_using` with the rotor model of the rotor vector ``R``
    (:mod:`hil.model.rotors`; off when ``R[R_ON]`` is 0): before each RK4 step
    :func:`rotor_substep` writes the motors' wrench into ``cmd`` (f and tau; f_l stays held),
    and a clipped motor raises FLAG_ROTOR_SATURATION. ``rotor_work``: ROTOR_WORK_ROWS x 4."""
    td = work[_TD_ROW, 0:TD_SIZE]
    td_step = work[_TD_ROW, 8 : 8 + TD_SIZE]
    for i in range(TD_SIZE):
        td[i] = np.nan
        td_step[i] = np.nan
    flags = 0
    with_rotors = R[rotors.R_ON] > 0.5
    k1, k2, k3, k4, xt, tmp = work[0], work[1], work[2], work[3], work[4], work[5, 0:6]
    for k in range(n_steps):
        if with_rotors and rotor_substep(R, x[IOMEGA : IOMEGA + 3], h, cmd, rotor_work):
            flags |= FLAG_ROTOR_SATURATION
        apply_disturbances(env, t0 + k * h, impulses, gusts, wind, E_WIND, E_FQUAD, E_FPAYLOAD)
        fk = _rk4_step(x, cmd, p, env, h, k * h, td_step, k1, k2, k3, k4, xt, tmp)
        if (fk & (FLAG_TOUCHDOWN_PLATFORM | FLAG_TOUCHDOWN_GROUND)) and math.isnan(td[0]):
            for i in range(TD_SIZE):
                td[i] = td_step[i]
        flags |= fk
        if fk & FLAG_NONFINITE:
            break
    tension, _ = _derivative_kernel(x, cmd, p, env, k1, tmp)
    return flags, tension, td


@njit(cache=True, error_model="numpy")
def cable_axis_response(x, cmd, p, env):  # pragma: no cover - compiled
    """(l_ddot, d l_ddot / d f_l) at state x under cmd, with the payload on the cable.

    q_ddot of (7) is affine in f_l, so two evaluations give the cable axis's acceleration and
    its gain (the inverse of the axis's effective mass, m M / (M + m) for a level vehicle). A
    stiff winch force is coupled implicitly with them (see ``hil.emulator.plant``).
    """
    r0, r1, r2 = _thrust_dir(x)
    f = cmd[C_F]
    out = np.empty(6)
    _outer_accel_kernel(x, f * r0, f * r1, f * r2, cmd[C_FL], p, env, out)
    a_l = out[3]
    _outer_accel_kernel(x, f * r0, f * r1, f * r2, cmd[C_FL] + 1.0, p, env, out)
    return a_l, out[3] - a_l


# ---------------------------------------------------------------------------------------------
# Public numpy API (not on the hot path): for controllers, tests and the analysis package.


def _env(
    wind: np.ndarray | None = None,
    f_ext_quad: np.ndarray | None = None,
    f_ext_payload: np.ndarray | None = None,
) -> np.ndarray:
    env = np.zeros(E_SIZE)
    env[E_GROUND_Z] = -np.inf
    if wind is not None:
        env[E_WIND : E_WIND + 3] = wind
    if f_ext_quad is not None:
        env[E_FQUAD : E_FQUAD + 3] = f_ext_quad
    if f_ext_payload is not None:
        env[E_FPAYLOAD : E_FPAYLOAD + 3] = f_ext_payload
    return env


def outer_loop_accel(
    q: np.ndarray,
    qdot: np.ndarray,
    force: np.ndarray,
    params: PlantParams,
    wind: np.ndarray | None = None,
    f_ext_quad: np.ndarray | None = None,
    f_ext_payload: np.ndarray | None = None,
) -> np.ndarray:
    """q_ddot of the outer loop (7), resistance included.

    q = [x, y, z, l, theta_x, theta_y], force = [f_x, f_y, f_z, f_l] with [f_x, f_y, f_z] the
    world-frame quadrotor force f*R*e3 and f_l the cable's generalized force (hover: -m g).
    """
    out = np.empty(6)
    F = np.ascontiguousarray(force[0:3], dtype=float)
    _outer_accel_kernel(
        np.concatenate([np.asarray(q, dtype=float)[0:6], np.asarray(qdot, dtype=float)[0:6]]),
        float(F[0]),
        float(F[1]),
        float(F[2]),
        float(force[3]),
        params.to_array(),
        _env(wind, f_ext_quad, f_ext_payload),
        out,
    )
    return out


def cable_tension(qdot: np.ndarray, f_l: float, params: PlantParams) -> float:
    """Tension in the cable, ``d_l * l_dot - f_l`` (from the l row of (7)); negative is slack."""
    return float(params.d_l * qdot[3] - f_l)


def _jacobian_parts(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sx, cx = np.sin(q[4]), np.cos(q[4])
    sy, cy = np.sin(q[5]), np.cos(q[5])
    u = np.array([sx * cy, sy, -cx * cy])
    ux = np.array([cx * cy, 0.0, sx * cy])
    uy = np.array([-sx * sy, cy, cx * sy])
    return u, ux, uy


def payload_jacobian(q: np.ndarray) -> np.ndarray:
    """J = [u, l du/dthx, l du/dthy] (3x3): xi_p_dot = xi_dot + J [l_dot, thx_dot, thy_dot]."""
    u, ux, uy = _jacobian_parts(q)
    return np.column_stack([u, q[3] * ux, q[3] * uy])


def mass_matrix(q: np.ndarray, params: PlantParams) -> np.ndarray:
    """M_c(q) of (7): [[(M+m) I3, m J], [m J^T, m diag(1, l^2 Cy^2, l^2)]], with the winch
    model's inertia J_w / r^2 added on the cable axis (hil.model.winch)."""
    J = payload_jacobian(q)
    Mc = np.zeros((6, 6))
    Mc[0:3, 0:3] = (params.M + params.m) * np.eye(3)
    Mc[0:3, 3:6] = params.m * J
    Mc[3:6, 0:3] = params.m * J.T
    cy = np.cos(q[5])
    Mc[3:6, 3:6] = params.m * np.diag([1.0, q[3] ** 2 * cy**2, q[3] ** 2])
    if params.winch.enabled:
        Mc[3, 3] += params.winch.cable_mass
    return Mc


def _mass_matrix_partials(q: np.ndarray, params: PlantParams) -> list[np.ndarray]:
    """dM_c/dq_k for k = 0..5 (analytic; M_c depends on l, theta_x, theta_y only)."""
    m = params.m
    l = q[3]
    sx, cx = np.sin(q[4]), np.cos(q[4])
    sy, cy = np.sin(q[5]), np.cos(q[5])
    _, ux, uy = _jacobian_parts(q)
    uxx = np.array([-sx * cy, 0.0, cx * cy])
    uxy = np.array([-cx * sy, 0.0, -sx * sy])
    uyy = np.array([-sx * cy, -sy, cx * cy])
    dJ = {
        3: np.column_stack([np.zeros(3), ux, uy]),
        4: np.column_stack([ux, l * uxx, l * uxy]),
        5: np.column_stack([uy, l * uxy, l * uyy]),
    }
    dD = {
        3: np.diag([0.0, 2 * l * cy**2, 2 * l]),
        4: np.zeros((3, 3)),
        5: np.diag([0.0, -2 * l**2 * cy * sy, 0.0]),
    }
    out = []
    for k in range(6):
        dM = np.zeros((6, 6))
        if k in dJ:
            dM[0:3, 3:6] = m * dJ[k]
            dM[3:6, 0:3] = m * dJ[k].T
            dM[3:6, 3:6] = m * dD[k]
        out.append(dM)
    return out


def coriolis_matrix(q: np.ndarray, qdot: np.ndarray, params: PlantParams) -> np.ndarray:
    """V_c(q, qdot) of (7) by the Christoffel symbols, so that M_c_dot - 2 V_c is skew (Prop. 1)."""
    dM = _mass_matrix_partials(q, params)
    C = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            C[i, j] = 0.5 * sum(
                (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * qdot[k] for k in range(6)
            )
    return C


def mass_matrix_dot(q: np.ndarray, qdot: np.ndarray, params: PlantParams) -> np.ndarray:
    """dM_c/dt along qdot."""
    dM = _mass_matrix_partials(q, params)
    return sum((dM[k] * qdot[k] for k in range(6)), np.zeros((6, 6)))


def gravity_vector(q: np.ndarray, params: PlantParams) -> np.ndarray:
    """G(q) of (7): dV/dq with V = M g z + m g z_p."""
    m, g = params.m, params.g
    sx, cx = np.sin(q[4]), np.cos(q[4])
    sy, cy = np.sin(q[5]), np.cos(q[5])
    l = q[3]
    return np.array(
        [0.0, 0.0, (params.M + m) * g, -m * g * cx * cy, m * g * l * sx * cy, m * g * l * cx * sy]
    )


def resistance_force(
    q: np.ndarray, qdot: np.ndarray, params: PlantParams, wind: np.ndarray | None = None
) -> np.ndarray:
    """F_r of (7): -[D_alpha (alpha_dot - [w, 0]); 0; 0] - d_p [I, J]^T (xi_p_dot - w)."""
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=float)
    J = payload_jacobian(q)
    vp = qdot[0:3] + J @ qdot[3:6]
    fp = -params.d_p * (vp - w)
    Fr = np.zeros(6)
    Fr[0:3] = -np.asarray(params.d_xi) * (qdot[0:3] - w) + fp
    Fr[3:6] = J.T @ fp
    Fr[3] -= params.d_l * qdot[3]
    return Fr


def regressor(q: np.ndarray, qdot: np.ndarray, wind: np.ndarray | None = None) -> np.ndarray:
    """Y (6x5) with F_r = Y @ [d_x, d_y, d_z, d_l, d_p]: the resistance is linear in the
    coefficients (used by the offline fit)."""
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=float)
    J = payload_jacobian(q)
    vp = qdot[0:3] + J @ qdot[3:6] - w
    Y = np.zeros((6, 5))
    for i in range(3):
        Y[i, i] = -(qdot[i] - w[i])
    Y[3, 3] = -qdot[3]
    Y[0:3, 4] = -vp
    Y[3:6, 4] = -(J.T @ vp)
    return Y


def total_energy(x: np.ndarray, params: PlantParams) -> float:
    """Kinetic plus potential energy of the outer loop and the rotor body, for state x."""
    q, qd = x[IX:IQDOT], x[IQDOT:IQW]
    Mc = mass_matrix(q, params)
    kinetic = 0.5 * qd @ Mc @ qd
    zp = q[2] - q[3] * np.cos(q[4]) * np.cos(q[5])
    potential = params.M * params.g * q[2] + params.m * params.g * zp
    omega = x[IOMEGA : IOMEGA + 3]
    rot = 0.5 * float(np.sum(np.asarray(params.J) * omega**2))
    return float(kinetic + potential + rot)


__all__ = [
    "FLAG_CONTACT_ATTACHED",
    "FLAG_END_STOP",
    "FLAG_NONFINITE",
    "FLAG_QUAD_GROUND",
    "FLAG_SLACK",
    "FLAG_TOUCHDOWN_GROUND",
    "FLAG_TOUCHDOWN_PLATFORM",
    "FLAG_WINCH_LIMIT",
    "PAYLOAD_FREE",
    "PAYLOAD_ON_GROUND",
    "advance",
    "advance_using",
    "cable_tension",
    "coriolis_matrix",
    "gravity_vector",
    "mass_matrix",
    "mass_matrix_dot",
    "outer_loop_accel",
    "payload_jacobian",
    "regressor",
    "resistance_force",
    "rk4_step",
    "total_energy",
]
