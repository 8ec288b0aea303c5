"""The outer loop (7) against an independent symbolic derivation from Section II-A of the paper.

The Lagrangian ``L = 1/2 M |xi_dot|^2 + 1/2 m |xi_p_dot|^2 - (M g z + m g z_p)`` with
``xi_p = xi + l [Sx Cy, Sy, -Cx Cy]`` and the virtual work
``dW = ([f R e3, f_l] + f_c)^T d alpha + f_p^T d xi_p + F_quad^T d xi + F_payload^T d xi_p``,
``f_c = -D_alpha (alpha_dot - [w, 0])``, ``f_p = -d_p (xi_p_dot - w)``, are written here in sympy
from the paper's statement alone; Lagrange's equations are formed by sympy's differentiation and
compared numerically with the model's closed-form solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import sympy as sp

from hil.model import (
    PlantParams,
    coriolis_matrix,
    gravity_vector,
    mass_matrix,
    mass_matrix_dot,
    outer_loop_accel,
    regressor,
    resistance_force,
)

N_STATES = 50
RTOL = 1e-9


@dataclass
class Symbolic:
    """Lambdified pieces of the symbolic derivation."""

    mass: Any  # (q, par) -> M_c (6x6)
    mass_dot: Any  # (q, qd, par) -> dM_c/dt
    coriolis: Any  # (q, qd, par) -> Coriolis/centrifugal vector (EL at qdd = 0, minus gravity)
    gravity: Any  # (q, par) -> dV/dq
    gen_force: Any  # (q, qd, par, F, f_l, w, Fq, Fp) -> Q (applied + resistance + external)
    resistance: Any  # (q, qd, par, w) -> Q with F = f_l = 0 and no external forces


@pytest.fixture(scope="module")
def sym() -> Symbolic:
    """Derive Lagrange's equations once per module."""
    t = sp.symbols("t")
    names = ("x", "y", "z", "l", "thx", "thy")
    qf = [sp.Function(n)(t) for n in names]
    q = sp.Matrix(sp.symbols("q0:6"))
    qd = sp.Matrix(sp.symbols("qd0:6"))
    qdd = sp.Matrix(sp.symbols("qdd0:6"))
    M, m, g = sp.symbols("M m g", positive=True)
    dx, dy, dz, dl, dp = sp.symbols("d_x d_y d_z d_l d_p", nonnegative=True)
    par = (M, m, g, dx, dy, dz, dl, dp)
    F = sp.Matrix(sp.symbols("F0:3"))
    f_l = sp.symbols("f_l")
    w = sp.Matrix(sp.symbols("w0:3"))
    Fq = sp.Matrix(sp.symbols("Fq0:3"))
    Fp = sp.Matrix(sp.symbols("Fp0:3"))

    # Positions as functions of time; velocities by sympy's time derivative.
    x, y, z, l, thx, thy = qf
    xi = sp.Matrix([x, y, z])
    xi_p = xi + l * sp.Matrix([sp.sin(thx) * sp.cos(thy), sp.sin(thy), -sp.cos(thx) * sp.cos(thy)])
    xi_dot = xi.diff(t)
    xi_p_dot = xi_p.diff(t)
    V = M * g * z + m * g * xi_p[2]
    L = M * (xi_dot.T * xi_dot)[0] / 2 + m * (xi_p_dot.T * xi_p_dot)[0] / 2 - V

    # Replace q(t), q'(t), q''(t) by plain symbols (highest derivative first).
    subs_dd = {qf[i].diff(t, 2): qdd[i] for i in range(6)}
    subs_d = {qf[i].diff(t): qd[i] for i in range(6)}
    subs_q = {qf[i]: q[i] for i in range(6)}

    def plain(expr: sp.Expr) -> sp.Expr:
        return expr.subs(subs_dd).subs(subs_d).subs(subs_q)

    qdots = [qfi.diff(t) for qfi in qf]
    el = sp.Matrix([sp.diff(L, qdots[i]).diff(t) - sp.diff(L, qf[i]) for i in range(6)]).applyfunc(
        plain
    )
    Mc = el.jacobian(qdd)
    el0 = el.subs(dict.fromkeys(qdd, 0))
    G = sp.Matrix([plain(sp.diff(V, qfi)) for qfi in qf])
    cor = el0 - G
    # dM_c/dt: write M_c back in terms of q(t) and differentiate in time.
    Mc_t = Mc.subs({q[i]: qf[i] for i in range(6)})
    Mc_dot = Mc_t.diff(t).applyfunc(plain)

    # Virtual work dW; the generalized force Q_i is its coefficient of dq_i.
    dq = sp.Matrix(sp.symbols("dq0:6"))
    d_alpha = sp.Matrix(dq[0:4])
    xi_p_q = xi_p.applyfunc(plain)
    d_xi_p = xi_p_q.jacobian(q) * dq
    d_xi = sp.Matrix(dq[0:3])
    alpha_dot = sp.Matrix(qd[0:4])
    air = sp.Matrix([w[0], w[1], w[2], 0])
    f_c = -sp.diag(dx, dy, dz, dl) * (alpha_dot - air)
    v_p = xi_p_dot.applyfunc(plain)
    f_p = -dp * (v_p - w)
    applied = sp.Matrix([F[0], F[1], F[2], f_l])
    dW = ((applied + f_c).T * d_alpha)[0] + ((f_p + Fp).T * d_xi_p)[0] + (Fq.T * d_xi)[0]
    dW = sp.expand(dW)
    Q = sp.Matrix([dW.coeff(dq[i]) for i in range(6)])
    zero_in = {F[0]: 0, F[1]: 0, F[2]: 0, f_l: 0}
    zero_in.update({Fq[i]: 0 for i in range(3)})
    zero_in.update({Fp[i]: 0 for i in range(3)})
    Q_r = Q.subs(zero_in)

    qs, qds = list(q), list(qd)
    opts: dict[str, Any] = {"modules": "numpy", "cse": True}
    return Symbolic(
        mass=sp.lambdify([qs, par], Mc, **opts),
        mass_dot=sp.lambdify([qs, qds, par], Mc_dot, **opts),
        coriolis=sp.lambdify([qs, qds, par], cor, **opts),
        gravity=sp.lambdify([qs, par], G, **opts),
        gen_force=sp.lambdify([qs, qds, par, list(F), f_l, list(w), list(Fq), list(Fp)], Q, **opts),
        resistance=sp.lambdify([qs, qds, par, list(w)], Q_r, **opts),
    )


def _par(p: PlantParams) -> tuple[float, ...]:
    return (p.M, p.m, p.g, *p.d_alpha, p.d_p)


def _cases(seed: int = 20240611) -> list[dict[str, Any]]:
    """Random states, inputs and disturbances over the whole envelope the brief asks for."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N_STATES):
        q = np.array(
            [
                *rng.uniform(-5.0, 5.0, 3),
                rng.uniform(0.1, 5.0),
                *rng.uniform(-1.4, 1.4, 2),
            ]
        )
        qd = np.array(
            [*rng.uniform(-3.0, 3.0, 3), rng.uniform(-5.0, 5.0), *rng.uniform(-5.0, 5.0, 2)]
        )
        params = PlantParams(
            M=rng.uniform(0.5, 4.0),
            m=rng.uniform(0.05, 1.5),
            g=9.81,
            d_alpha=tuple(rng.uniform(0.05, 1.0, 4)),
            d_p=rng.uniform(0.05, 1.0),
        )
        out.append(
            {
                "q": q,
                "qd": qd,
                "params": params,
                "F": rng.uniform(-10.0, 30.0, 3),
                "f_l": rng.uniform(-10.0, 2.0),
                "w": rng.uniform(-4.0, 4.0, 3),
                "Fq": rng.uniform(-3.0, 3.0, 3),
                "Fp": rng.uniform(-2.0, 2.0, 3),
            }
        )
    return out


CASES = _cases()


def _max_rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest entry error relative to the largest entry of the reference."""
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


def test_outer_loop_accel_matches_lagrange_equations(sym: Symbolic) -> None:
    """q_ddot of (7) with drag, wind and external forces solves the sympy Lagrange equations."""
    worst = 0.0
    for c in CASES:
        par = _par(c["params"])
        Mc = np.array(sym.mass(c["q"], par), dtype=float)
        rest = np.array(sym.coriolis(c["q"], c["qd"], par), dtype=float).ravel()
        rest += np.array(sym.gravity(c["q"], par), dtype=float).ravel()
        Q = np.array(
            sym.gen_force(c["q"], c["qd"], par, c["F"], c["f_l"], c["w"], c["Fq"], c["Fp"]),
            dtype=float,
        ).ravel()
        expected = np.linalg.solve(Mc, Q - rest)
        force = np.array([*c["F"], c["f_l"]])
        got = outer_loop_accel(
            c["q"],
            c["qd"],
            force,
            c["params"],
            wind=c["w"],
            f_ext_quad=c["Fq"],
            f_ext_payload=c["Fp"],
        )
        err = _max_rel(got, expected)
        worst = max(worst, err)
        assert err < RTOL, f"q={c['q']}, qd={c['qd']}: got {got}, expected {expected}"
    assert worst < RTOL


def test_outer_loop_accel_is_not_trivially_close() -> None:
    """The comparison discriminates: dropping the payload drag changes q_ddot far beyond 1e-9."""
    c = CASES[0]
    force = np.array([*c["F"], c["f_l"]])
    a = outer_loop_accel(c["q"], c["qd"], force, c["params"], wind=c["w"])
    b = outer_loop_accel(c["q"], c["qd"], force, c["params"].replace(d_p=0.0), wind=c["w"])
    assert _max_rel(a, b) > 1e-3


def test_mass_matrix_matches_hessian_of_lagrangian(sym: Symbolic) -> None:
    """M_c(q) equals d^2 L / d qdot^2 of the symbolic Lagrangian and is symmetric positive."""
    for c in CASES:
        ref = np.array(sym.mass(c["q"], _par(c["params"])), dtype=float)
        got = mass_matrix(c["q"], c["params"])
        assert _max_rel(got, ref) < 1e-12
        assert np.allclose(got, got.T, rtol=0.0, atol=0.0)
        assert np.all(np.linalg.eigvalsh(got) > 0.0)


def test_gravity_vector_matches_potential_gradient(sym: Symbolic) -> None:
    """G(q) equals dV/dq of V = M g z + m g z_p."""
    for c in CASES:
        ref = np.array(sym.gravity(c["q"], _par(c["params"])), dtype=float).ravel()
        got = gravity_vector(c["q"], c["params"])
        assert _max_rel(got, ref) < 1e-12


def test_resistance_force_matches_virtual_work(sym: Symbolic) -> None:
    """F_r equals the generalized force of f_c and f_p (air-relative) from the virtual work."""
    for c in CASES:
        par = _par(c["params"])
        ref = np.array(sym.resistance(c["q"], c["qd"], par, c["w"]), dtype=float).ravel()
        got = resistance_force(c["q"], c["qd"], c["params"], wind=c["w"])
        assert _max_rel(got, ref) < 1e-12
        ref0 = np.array(sym.resistance(c["q"], c["qd"], par, np.zeros(3)), dtype=float).ravel()
        assert _max_rel(resistance_force(c["q"], c["qd"], c["params"]), ref0) < 1e-12


def test_mass_matrix_dot_matches_time_derivative(sym: Symbolic) -> None:
    """mass_matrix_dot equals sympy's d/dt M_c(q(t)) along qdot."""
    for c in CASES:
        ref = np.array(sym.mass_dot(c["q"], c["qd"], _par(c["params"])), dtype=float)
        got = mass_matrix_dot(c["q"], c["qd"], c["params"])
        assert _max_rel(got, ref) < 1e-12


def test_property1_skew_symmetry(sym: Symbolic) -> None:
    """Property 1: M_c_dot - 2 V_c is skew-symmetric (M_c_dot from sympy), chi^T(.)chi = 0."""
    rng = np.random.default_rng(7)
    for c in CASES:
        Mdot = np.array(sym.mass_dot(c["q"], c["qd"], _par(c["params"])), dtype=float)
        S = Mdot - 2.0 * coriolis_matrix(c["q"], c["qd"], c["params"])
        scale = float(np.max(np.abs(Mdot)))
        assert float(np.max(np.abs(S + S.T))) < 1e-12 * scale
        chi = rng.normal(size=6)
        assert abs(chi @ S @ chi) < 1e-11 * scale * (chi @ chi)


def test_coriolis_matrix_times_qdot_matches_symbolic(sym: Symbolic) -> None:
    """V_c(q, qdot) qdot equals the Coriolis/centrifugal terms of Lagrange's equations."""
    for c in CASES:
        ref = np.array(sym.coriolis(c["q"], c["qd"], _par(c["params"])), dtype=float).ravel()
        got = coriolis_matrix(c["q"], c["qd"], c["params"]) @ c["qd"]
        assert _max_rel(got, ref) < 1e-12


def test_regressor_reproduces_resistance_force() -> None:
    """F_r is linear in the coefficients: Y(q, qdot) [d_x, d_y, d_z, d_l, d_p] = F_r."""
    for c in CASES:
        p = c["params"]
        theta = np.array([*p.d_alpha, p.d_p])
        for wind in (None, c["w"]):
            got = regressor(c["q"], c["qd"], wind=wind) @ theta
            ref = resistance_force(c["q"], c["qd"], p, wind=wind)
            assert _max_rel(got, ref) < 1e-13
