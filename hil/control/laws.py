"""The control laws as compiled kernels over packed vectors.

One code path for single and batch runs.

Readings of the printed formulas (DESIGN.md §5), each a choice made here:

* (16) ``u = -K_p e_alpha - K_d e_alpha_dot + M Xi_d + m Psi_d + Phi_hat``, with Xi_d and Psi_d as
  printed; N's third entry ``(M+m)(g + z_d)`` is read ``(M+m)(g + z_d_ddot)`` (a lost dot).
* (17) ``omega_hat_k_dot = -Gamma_k phi_k eps_k_dot``: the ``eps_dot`` terms are the error rates
  ``e_k_dot``. phi_z's second entry reads ``-l_dot Cx Cy + 2 l (...)`` (the print lost the dot on
  l). The factor 2 in phi_x, phi_y, phi_z is kept as printed. The update is integrated by forward
  Euler at the controller rate, after the control of the current tick is computed.
* (18)-(19): ``r3d = f_xi / |f_xi|``; the printed ``R_d = [r2d x r3d; r2d; r3d]`` is read as the
  columns ``[r1d, r2d, r3d]`` with ``r2d = (r3d x r1a)/|r3d x r1a|``, ``r1a = [cos psi_d,
  sin psi_d, 0]``, ``r1d = r2d x r3d`` (then R_d e3 = r3d as the text requires). ``f = f_xi^T R
  e3``. Omega_d and Omega_d_dot come from backward differences of R_d at the controller rate
  (zero on the first tick, and when the feed-forward is switched off). D_Omega_hat is a fixed
  estimate from the gains (the paper gives no update law for it).
* PD and LQR (Section IV-C) regulate to the final point p_d: ``e_p = alpha - p_d``,
  ``e_p_dot = alpha_dot``, with gravity compensation ``[0, 0, (M+m) g, -m g]``; the LQR swing terms
  act on ``[theta_x, theta_y, 0, 0]`` and their rates; the gains are the printed matrices.
* After the payload is released the controller drops the payload from its model (m = 0 in the
  feed-forward and the gravity compensation) and sends f_l = 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.frames_jit import rotation_from_unit_quat
from hil.model import state

# Controller kinds.
KIND_ADAPTIVE = 0
KIND_PD = 1
KIND_LQR = 2

# Packed gains G.
G_KIND = 0
G_KP = 1  # 4x4 row-major, 1..16
G_KD = 17  # 4x4, 17..32
G_KTH = 33  # 4x4 acting on [theta_x, theta_y, 0, 0]
G_KTHD = 49  # 4x4 acting on [theta_x_dot, theta_y_dot, 0, 0]
G_GAMMA = 65  # diag of Gamma_x, Gamma_y, Gamma_z, Gamma_l (8)
G_KR = 73
G_KOMEGA = 74
G_M = 75  # controller's model of M, m, g
G_m = 76
G_g = 77
G_J = 78  # 78..80
G_DOMEGA_HAT = 81  # 81..83
G_F_MAX = 84  # thrust limit (inf: off)
G_FL_MAX = 85  # |f_l| limit (inf: off)
G_PD = 86  # final point p_d (4) for the regulators
G_YAW = 90
G_RATE_FF = 91  # 1: Omega_d, Omega_d_dot feed-forward from R_d; 0: off
G_DT = 92
G_SIZE = 93

# Packed controller state S.
S_OMEGA_HAT = 0  # 8
S_ESTIMATES = slice(S_OMEGA_HAT, S_OMEGA_HAT + state.ESTIMATES_SIZE)  # omega_hat in S
S_RD_PREV = 8  # 9, row-major
S_OMD_PREV = 17  # 3
S_HAS_PREV = 20
S_RELEASED = 21
S_SIZE = 22

# Measurement Y, reference R and output O: the layouts of hil/model/state.py.
Y_Q = state.IX
Y_QD = state.IQDOT
Y_QUAT = state.IQW
Y_OMEGA = state.IOMEGA
Y_SIZE = state.MEASUREMENT_SIZE
R_ALPHA, R_ALPHA_DOT, R_ALPHA_DDOT = state.R_ALPHA, state.R_ALPHA_DOT, state.R_ALPHA_DDOT
O_F, O_TAU, O_FL, O_FXI = state.U_F, state.U_TAU, state.U_FL, state.U_FXI
O_SIZE = state.CONTROL_SIZE


@njit(cache=True, error_model="numpy")
def adaptive_outer(y, ref, G, S, u):  # pragma: no cover - compiled
    """u = [f_xi, f_l] of (16) and the update (17) of omega_hat (in S)."""
    M = G[G_M]
    m = 0.0 if S[S_RELEASED] > 0.5 else G[G_m]
    g = G[G_g]
    x_dot, y_dot, z_dot = y[Y_QD], y[Y_QD + 1], y[Y_QD + 2]
    l = y[Y_Q + 3]
    ld = y[Y_QD + 3]
    sx, cx = math.sin(y[Y_Q + 4]), math.cos(y[Y_Q + 4])
    sy, cy = math.sin(y[Y_Q + 5]), math.cos(y[Y_Q + 5])
    tx, ty = y[Y_QD + 4], y[Y_QD + 5]
    xdd, ydd, zdd = ref[R_ALPHA_DDOT], ref[R_ALPHA_DDOT + 1], ref[R_ALPHA_DDOT + 2]
    ldd = ref[R_ALPHA_DDOT + 3]
    ld_d = ref[R_ALPHA_DOT + 3]
    e = (
        y[Y_Q] - ref[R_ALPHA], y[Y_Q + 1] - ref[R_ALPHA + 1], y[Y_Q + 2] - ref[R_ALPHA + 2],
        y[Y_Q + 3] - ref[R_ALPHA + 3],
    )  # fmt: skip
    ed = (
        y[Y_QD] - ref[R_ALPHA_DOT], y[Y_QD + 1] - ref[R_ALPHA_DOT + 1],
        y[Y_QD + 2] - ref[R_ALPHA_DOT + 2], y[Y_QD + 3] - ref[R_ALPHA_DOT + 3],
    )  # fmt: skip
    ux_dot = tx * cx * cy - ty * sx * sy  # d/dt (Sx Cy)
    uz_dot = tx * cy * sx + ty * cx * sy  # d/dt (-Cx Cy)
    Xi = (xdd, ydd, zdd + g, 0.0)
    Psi = (
        xdd + sx * cy * ldd + ux_dot * ld_d,
        ydd + sy * ldd + ty * cy * ld_d,
        zdd - cx * cy * ldd + uz_dot * ld_d + g,
        ldd + sx * cy * xdd + sy * ydd - cx * cy * zdd - g,
    )
    released = S[S_RELEASED] > 0.5  # then the payload's regressor terms are 0
    phi = (
        x_dot, 0.0 if released else ld * sx * cy + 2.0 * l * ux_dot,
        y_dot, 0.0 if released else ld * sy + 2.0 * l * ty * cy,
        z_dot, 0.0 if released else -ld * cx * cy + 2.0 * l * uz_dot,
        ld, 0.0 if released else sx * cy * x_dot + sy * y_dot - cx * cy * z_dot,
    )  # fmt: skip
    for i in range(4):
        acc = 0.0
        for j in range(4):
            acc += -G[G_KP + 4 * i + j] * e[j] - G[G_KD + 4 * i + j] * ed[j]
        est = phi[2 * i] * S[S_OMEGA_HAT + 2 * i] + phi[2 * i + 1] * S[S_OMEGA_HAT + 2 * i + 1]
        u[i] = acc + M * Xi[i] + m * Psi[i] + est
    dt = G[G_DT]
    for i in range(4):
        for k in range(2):
            j = 2 * i + k
            S[S_OMEGA_HAT + j] -= dt * G[G_GAMMA + j] * phi[j] * ed[i]


@njit(cache=True, error_model="numpy")
def linear_outer(y, G, S, u):  # pragma: no cover - compiled
    """u of the PD / LQR regulators of Section IV-C, to the final point p_d."""
    M = G[G_M]
    m = 0.0 if S[S_RELEASED] > 0.5 else G[G_m]
    g = G[G_g]
    th = (y[Y_Q + 4], y[Y_Q + 5], 0.0, 0.0)
    thd = (y[Y_QD + 4], y[Y_QD + 5], 0.0, 0.0)
    ff = (0.0, 0.0, (M + m) * g, -m * g)
    for i in range(4):
        acc = ff[i]
        for j in range(4):
            ep = y[Y_Q + j] - G[G_PD + j]
            acc -= G[G_KP + 4 * i + j] * ep + G[G_KD + 4 * i + j] * y[Y_QD + j]
            acc -= G[G_KTH + 4 * i + j] * th[j] + G[G_KTHD + 4 * i + j] * thd[j]
        u[i] = acc


@njit(cache=True, error_model="numpy", inline="always")
def _cross(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """a x b of 3-vectors, in np.cross's order of operations."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy")
def attitude(y, fxi, G, S, out):  # pragma: no cover - compiled
    """Thrust (18) and torque (19) for the desired force f_xi; writes [f, tau] into out.

    Scalar locals throughout (no arrays made per tick); the 3x3 products A^T B and A v are
    summed over the shared index in order, as np.cross and the former matrix helpers did."""
    R = rotation_from_unit_quat(y[Y_QUAT], y[Y_QUAT + 1], y[Y_QUAT + 2], y[Y_QUAT + 3])
    n = math.sqrt(fxi[0] ** 2 + fxi[1] ** 2 + fxi[2] ** 2)
    if n < 1e-9:
        r30, r31, r32 = 0.0, 0.0, 1.0
    else:
        r30, r31, r32 = fxi[0] / n, fxi[1] / n, fxi[2] / n
    psi = G[G_YAW]
    r20, r21, r22 = _cross(r30, r31, r32, math.cos(psi), math.sin(psi), 0.0)
    n2 = math.sqrt(r20**2 + r21**2 + r22**2)
    if n2 < 1e-9:  # r1a parallel to r3: fall back to the world y axis as the reference
        r20, r21, r22 = _cross(r30, r31, r32, 0.0, 1.0, 0.0)
        n2 = math.sqrt(r20**2 + r21**2 + r22**2)
    r20, r21, r22 = r20 / n2, r21 / n2, r22 / n2
    r10, r11, r12 = _cross(r20, r21, r22, r30, r31, r32)
    # R_d = [r1, r2, r3] as columns: rd[3 i + j] = R_d[i, j]
    rd = (r10, r20, r30, r11, r21, r31, r12, r22, r32)
    dt = G[G_DT]
    omd0 = omd1 = omd2 = 0.0
    omdd0 = omdd1 = omdd2 = 0.0
    if G[G_RATE_FF] > 0.5 and S[S_HAS_PREV] > 0.5:
        p = S_RD_PREV

        def a(i, j):  # (R_d,prev^T R_d)[i, j]; Omega_d from its skew part
            return S[p + i] * rd[j] + S[p + 3 + i] * rd[3 + j] + S[p + 6 + i] * rd[6 + j]

        omd0 = 0.5 * (a(2, 1) - a(1, 2)) / dt
        omd1 = 0.5 * (a(0, 2) - a(2, 0)) / dt
        omd2 = 0.5 * (a(1, 0) - a(0, 1)) / dt
        omdd0 = (omd0 - S[S_OMD_PREV]) / dt
        omdd1 = (omd1 - S[S_OMD_PREV + 1]) / dt
        omdd2 = (omd2 - S[S_OMD_PREV + 2]) / dt
    for k in range(9):
        S[S_RD_PREV + k] = rd[k]
    S[S_OMD_PREV], S[S_OMD_PREV + 1], S[S_OMD_PREV + 2] = omd0, omd1, omd2
    S[S_HAS_PREV] = 1.0

    def rd_t_r(i, j):  # (R_d^T R)[i, j]
        return rd[i] * R[0, j] + rd[3 + i] * R[1, j] + rd[6 + i] * R[2, j]

    def r_t_rd(i, j):  # (R^T R_d)[i, j]
        return R[0, i] * rd[j] + R[1, i] * rd[3 + j] + R[2, i] * rd[6 + j]

    eR0 = 0.5 * (rd_t_r(2, 1) - r_t_rd(2, 1))
    eR1 = 0.5 * (rd_t_r(0, 2) - r_t_rd(0, 2))
    eR2 = 0.5 * (rd_t_r(1, 0) - r_t_rd(1, 0))
    w0 = r_t_rd(0, 0) * omd0 + r_t_rd(0, 1) * omd1 + r_t_rd(0, 2) * omd2
    w1 = r_t_rd(1, 0) * omd0 + r_t_rd(1, 1) * omd1 + r_t_rd(1, 2) * omd2
    w2 = r_t_rd(2, 0) * omd0 + r_t_rd(2, 1) * omd1 + r_t_rd(2, 2) * omd2
    wd0 = r_t_rd(0, 0) * omdd0 + r_t_rd(0, 1) * omdd1 + r_t_rd(0, 2) * omdd2
    wd1 = r_t_rd(1, 0) * omdd0 + r_t_rd(1, 1) * omdd1 + r_t_rd(1, 2) * omdd2
    wd2 = r_t_rd(2, 0) * omdd0 + r_t_rd(2, 1) * omdd1 + r_t_rd(2, 2) * omdd2
    eR, w, wd = (eR0, eR1, eR2), (w0, w1, w2), (wd0, wd1, wd2)
    gyro = _cross(w0, w1, w2, G[G_J] * w0, G[G_J + 1] * w1, G[G_J + 2] * w2)
    kR, kO = G[G_KR], G[G_KOMEGA]
    for i in range(3):
        om = y[Y_OMEGA + i]
        out[O_TAU + i] = (
            -kR * eR[i] - kO * (om - w[i]) + G[G_DOMEGA_HAT + i] * om + G[G_J + i] * wd[i] + gyro[i]
        )
    f = fxi[0] * R[0, 2] + fxi[1] * R[1, 2] + fxi[2] * R[2, 2]
    if f < 0.0:
        f = 0.0
    if f > G[G_F_MAX]:
        f = G[G_F_MAX]
    out[O_F] = f


@njit(cache=True, error_model="numpy")
def control_step(y, ref, G, S, out):  # pragma: no cover - compiled
    """One controller tick: outer law (adaptive (16)-(17), PD or LQR), then (18)-(19).

    y: measurement [q, qdot, q_wxyz, Omega]; ref: [alpha_d, alpha_d_dot, alpha_d_ddot];
    out: [f, tau_x, tau_y, tau_z, f_l, f_xi_x, f_xi_y, f_xi_z].
    """
    u = np.empty(4)
    kind = int(G[G_KIND])
    if kind == KIND_ADAPTIVE:
        adaptive_outer(y, ref, G, S, u)
    else:
        linear_outer(y, G, S, u)
    fl = u[3]
    if S[S_RELEASED] > 0.5:
        fl = 0.0
    lim = G[G_FL_MAX]
    if fl > lim:
        fl = lim
    elif fl < -lim:
        fl = -lim
    out[O_FL] = fl
    for i in range(3):
        out[O_FXI + i] = u[i]
    attitude(y, u[0:3], G, S, out)
