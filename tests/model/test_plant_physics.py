"""Physics of the compiled plant: equilibrium, conservation laws, pendulum periods, the inner loop
on SO(3), spool end stops and slack, payload free flight and touchdown.

Everything runs through the compiled ``advance`` over the flat state of :mod:`hil.model.state`
with cmd = [f, tau_x, tau_y, tau_z, f_l].
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hil.model import PlantParams, initial_state, mass_matrix, outer_loop_accel, total_energy
from hil.model import dynamics as dyn
from hil.model.state import (
    IOMEGA,
    IP_PAYLOAD,
    IQW,
    IV_PAYLOAD,
    PAYLOAD_FREE,
    PAYLOAD_MODE,
    PAYLOAD_ON_CABLE,
    PAYLOAD_ON_GROUND,
    PAYLOAD_ON_PLATFORM,
)

H = 1e-3  # plant step (s), as in the sim
NO_DRAG = {"d_alpha": (0.0, 0.0, 0.0, 0.0), "d_p": 0.0, "D_Omega": (0.0, 0.0, 0.0)}


def make_env(
    ground: float = -np.inf,
    plat: tuple[float, float, float] = (0.0, 0.0, 0.0),
    plat_v: tuple[float, float, float] = (0.0, 0.0, 0.0),
    half: tuple[float, float] = (0.0, 0.0),
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Packed environment (E_* layout); no platform unless half sizes are given."""
    env = np.zeros(dyn.E_SIZE)
    env[dyn.E_PLAT : dyn.E_PLAT + 3] = plat
    env[dyn.E_PLAT_V : dyn.E_PLAT_V + 3] = plat_v
    env[dyn.E_PLAT_HALF : dyn.E_PLAT_HALF + 2] = half
    env[dyn.E_GROUND_Z] = ground
    env[dyn.E_WIND : dyn.E_WIND + 3] = wind
    return env


def run(
    x: np.ndarray, cmd: np.ndarray, p: np.ndarray, env: np.ndarray, n: int, h: float = H
) -> tuple[int, float, np.ndarray]:
    """advance x by n plant steps; no disturbances beyond the wind packed in env."""
    from hil.model.disturbances import pack_gusts, pack_impulses

    wind = env[dyn.E_WIND : dyn.E_WIND + 3].copy()
    flags, tension, td = dyn.advance(
        x, np.asarray(cmd, dtype=float), p, env, h, n, 0.0, pack_impulses([]), pack_gusts([]), wind
    )
    return int(flags), float(tension), np.asarray(td)


def hover_cmd(p: PlantParams, f_l_scale: float = 1.0) -> np.ndarray:
    return np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, -f_l_scale * p.m * p.g])


def quat_to_R(qw: float, qx: float, qy: float, qz: float) -> np.ndarray:
    """Body-to-world rotation of a unit quaternion (w, x, y, z)."""
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def linear_momentum(x: np.ndarray, p: PlantParams) -> np.ndarray:
    """Total linear momentum of quadrotor + attached payload: the xi rows of M_c qdot."""
    return (mass_matrix(x[0:6], p) @ x[6:12])[0:3]


def kinetic_energy(x: np.ndarray, p: PlantParams) -> float:
    return float(0.5 * x[6:12] @ mass_matrix(x[0:6], p) @ x[6:12])


# ---------------------------------------------------------------------------------------------
# Equilibrium


def test_hover_input_gives_zero_acceleration_and_the_state_stays_put() -> None:
    """At f = (M+m) g, f_l = -m g, level attitude, theta = 0 the plant is in equilibrium."""
    p = PlantParams()
    for l in (0.3, 1.0, 4.0):
        q = np.array([1.0, -2.0, 5.0, l, 0.0, 0.0])
        assert np.max(np.abs(outer_loop_accel(q, np.zeros(6), p.hover_force(), p))) < 1e-12
    x0 = initial_state(np.array([1.0, -2.0, 5.0, 1.5]))
    x = x0.copy()
    flags, tension, _ = run(x, hover_cmd(p), p.to_array(), make_env(), 10_000)
    assert flags == 0
    assert np.max(np.abs(x - x0)) < 1e-12
    assert tension == pytest.approx(p.m * p.g, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Energy


def _orbit_state(p: PlantParams, f_l: float, r: float, l_dot: float) -> np.ndarray:
    """A conical orbit of the payload around the quadrotor (plus a reeling perturbation).

    In the frame of the centre of mass, the relative vector r = xi_p - xi of reduced mass
    mu = M m/(M+m) feels the constant central force f_l and the uniform field -m g e3 (with
    hover thrust); |f_l| > m g gives a circular orbit at cone angle acos(m g/|f_l|) and rate
    sqrt(|f_l|/(mu r)), so the cable length stays bounded.
    """
    M, m = p.M, p.m
    phi = np.arccos(m * p.g / abs(f_l))
    mu = M * m / (M + m)
    om = np.sqrt(abs(f_l) / (mu * r))
    x = initial_state(np.array([0.0, 0.0, 10.0, r]), (phi, 0.0))
    u = np.array([np.sin(phi), 0.0, -np.cos(phi)])
    v_rel = np.array([0.0, om * r * np.sin(phi), 0.0]) + l_dot * u
    x[6:9] = -m / (M + m) * v_rel  # centre of mass at rest
    x[9], x[10], x[11] = l_dot, 0.0, om * np.sin(phi)
    return x


def test_energy_conserved_with_constant_thrust_and_spool_force() -> None:
    """No drag, R fixed: E = T + V - F.xi - f_l l is conserved by a swinging, reeling payload."""
    p = PlantParams(l_max=50.0, **NO_DRAG)
    cmd = hover_cmd(p, f_l_scale=1.5)
    f, f_l = cmd[0], cmd[4]
    x = _orbit_state(p, f_l, r=1.5, l_dot=0.4)

    def energy(s: np.ndarray) -> float:
        return total_energy(s, p) - f * s[2] - f_l * s[3]

    e0, k0 = energy(x), kinetic_energy(x, p)
    pa, env = p.to_array(), make_env()
    drift, ls, ths = 0.0, [], []
    for _ in range(100):
        flags, _, _ = run(x, cmd, pa, env, 100)
        assert flags == 0
        drift = max(drift, abs(energy(x) - e0))
        ls.append(x[3])
        ths.append(np.max(np.abs(x[4:6])))
    assert drift / k0 < 1e-6
    assert max(ls) - min(ls) > 0.1  # the cable really reels in and out
    assert max(ths) > 0.5  # and the payload really swings


def test_drag_dissipates_exactly_the_resistance_power() -> None:
    """With drag (no wind) dE/dt = -(alpha_dot^T D_alpha alpha_dot + d_p |xi_p_dot|^2) <= 0."""
    p = PlantParams(l_max=50.0, d_alpha=(0.3, 0.2, 0.4, 0.5), d_p=0.25, D_Omega=(0.0, 0.0, 0.0))
    cmd = hover_cmd(p, f_l_scale=1.5)
    f, f_l = cmd[0], cmd[4]
    x = _orbit_state(p, f_l, r=1.5, l_dot=0.4)

    def energy(s: np.ndarray) -> float:
        return total_energy(s, p) - f * s[2] - f_l * s[3]

    def power(s: np.ndarray) -> float:
        ad = s[6:10]
        vp = (mass_matrix(s[0:6], p)[3:6, 0:3] / p.m).T @ s[9:12] + s[6:9]
        return float(ad @ (np.asarray(p.d_alpha) * ad) + p.d_p * vp @ vp)

    pa, env = p.to_array(), make_env()
    e = [energy(x)]
    pw = [power(x)]
    for _ in range(2000):
        run(x, cmd, pa, env, 1)
        e.append(energy(x))
        pw.append(power(x))
    e_arr, pw_arr = np.array(e), np.array(pw)
    assert np.all(np.diff(e_arr) <= 1e-12)
    loss = e_arr[0] - e_arr[-1]
    dissipated = float(np.sum(0.5 * (pw_arr[1:] + pw_arr[:-1])) * H)  # trapezoid
    assert loss > 0.1
    assert loss == pytest.approx(dissipated, rel=1e-5)


def test_free_fall_with_free_cable() -> None:
    """Free fall with a free cable: E conserved, CM falls freely, payload drifts straight."""
    p = PlantParams(l_max=50.0, **NO_DRAG)
    x = initial_state(np.array([0.5, -1.0, 100.0, 1.2]), (0.4, -0.3))
    x[6:12] = [0.3, -0.2, 0.5, 0.6, 1.2, -0.8]
    M, m = p.M, p.m

    def rel(s: np.ndarray) -> np.ndarray:
        q = s[0:6]
        return q[3] * np.array(
            [np.sin(q[4]) * np.cos(q[5]), np.sin(q[5]), -np.cos(q[4]) * np.cos(q[5])]
        )

    def rel_vel(s: np.ndarray) -> np.ndarray:
        return (mass_matrix(s[0:6], p)[0:3, 3:6] / m) @ s[9:12]

    r0, v0 = rel(x), rel_vel(x)
    c0 = x[0:3] + m / (M + m) * r0
    cv0 = x[6:9] + m / (M + m) * v0
    e0 = total_energy(x, p)
    cmd = np.zeros(5)
    pa, env = p.to_array(), make_env()
    for k in range(1, 16):
        flags, _, _ = run(x, cmd, pa, env, 100)
        assert (flags & ~dyn.FLAG_SLACK) == 0  # zero tension may read as slack; nothing else
        t = k * 0.1
        assert abs(total_energy(x, p) - e0) < 1e-9 * abs(e0)
        assert np.max(np.abs(rel(x) - (r0 + v0 * t))) < 1e-9
        c = x[0:3] + m / (M + m) * rel(x)
        c_ref = c0 + cv0 * t - 0.5 * p.g * t * t * np.array([0.0, 0.0, 1.0])
        assert np.max(np.abs(c - c_ref)) < 1e-9
    assert x[3] > 2.0  # the cable paid out on the way


# ---------------------------------------------------------------------------------------------
# Small swings


def _swing_period(p: PlantParams, l: float, cmd: np.ndarray, t_end: float) -> np.ndarray:
    """Full periods of theta_x from its zero crossings after a 1-degree release at rest."""
    x = initial_state(np.array([0.0, 0.0, 10.0, l]), (np.deg2rad(1.0), 0.0))
    pa, env = p.to_array(), make_env()
    stride = 5
    n = round(t_end / (H * stride))
    th = np.empty(n + 1)
    th[0] = x[4]
    for k in range(n):
        run(x, cmd, pa, env, stride)
        th[k + 1] = x[4]
    t = np.arange(n + 1) * H * stride
    i = np.nonzero(np.sign(th[:-1]) != np.sign(th[1:]))[0]
    tc = t[i] - th[i] * (t[i + 1] - t[i]) / (th[i + 1] - th[i])
    return np.diff(tc[::2])


@pytest.mark.parametrize("l", [0.5, 1.0, 2.5])
def test_small_swing_period_with_the_quadrotor_held(l: float) -> None:
    """With the quadrotor held (M = 1e6 kg) the small-swing period is 2 pi sqrt(l/g)."""
    p = PlantParams(M=1e6, **NO_DRAG)
    expected = 2 * np.pi * np.sqrt(l / p.g)
    periods = _swing_period(p, l, hover_cmd(p), 1.3 * expected)
    assert periods.size >= 1
    assert periods[0] == pytest.approx(expected, rel=0.01)


@pytest.mark.parametrize("l", [0.5, 1.0, 2.5])
def test_small_swing_period_with_a_free_quadrotor(l: float) -> None:
    """With a free quadrotor under hover thrust the period is 2 pi / sqrt(g (M+m)/(M l))."""
    p = PlantParams(**NO_DRAG)
    expected = 2 * np.pi / np.sqrt(p.g * (p.M + p.m) / (p.M * l))
    periods = _swing_period(p, l, hover_cmd(p), 1.3 * expected)
    assert periods.size >= 1
    assert periods[0] == pytest.approx(expected, rel=0.01)
    assert abs(periods[0] / (2 * np.pi * np.sqrt(l / p.g)) - 1.0) > 0.05  # distinguishable


@pytest.mark.parametrize("M", [1e6, 2.0])
def test_swing_period_on_the_end_stop_holds_for_ten_seconds(M: float) -> None:
    """With the spool on its end stop the cable is rigid: every period over 10 s matches."""
    l = 1.0
    p = PlantParams(M=M, l_max=l, **NO_DRAG)
    expected = 2 * np.pi / np.sqrt(p.g * (p.M + p.m) / (p.M * l))
    periods = _swing_period(p, l, hover_cmd(p, f_l_scale=0.99), 10.0)
    assert periods.size >= 4
    assert np.max(np.abs(periods / expected - 1.0)) < 1e-3


# ---------------------------------------------------------------------------------------------
# Inner loop (8)-(9)


def test_quaternion_stays_unit_and_R_orthonormal_under_tumbling_torque() -> None:
    """Under a tumbling torque the quaternion keeps unit norm and R stays in SO(3) for 10 s."""
    p = PlantParams()
    x = initial_state(np.array([0.0, 0.0, 50.0, 1.0]))
    cmd = np.array([(p.M + p.m) * p.g, 0.02, -0.015, 0.01, -p.m * p.g])
    pa, env = p.to_array(), make_env()
    for _ in range(100):
        run(x, cmd, pa, env, 100)
        qv = x[IQW : IQW + 4]
        assert abs(np.linalg.norm(qv) - 1.0) < 1e-12
        R = quat_to_R(*qv)
        assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-12
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(x[IOMEGA : IOMEGA + 3]) > 1.0  # it really tumbles


def test_inner_loop_matches_an_independent_integration() -> None:
    """R and Omega follow R_dot = R sk(Omega), J Omega_dot = tau - Omega x J Omega - D Omega."""
    p = PlantParams(J=(0.01, 0.02, 0.03), D_Omega=(0.004, 0.006, 0.005))
    tau = np.array([0.02, -0.015, 0.01])
    Jd, D = np.asarray(p.J), np.asarray(p.D_Omega)
    x = initial_state(np.array([0.0, 0.0, 50.0, 1.0]))
    x[IOMEGA : IOMEGA + 3] = [1.0, -2.0, 0.5]

    def rhs(_t: float, s: np.ndarray) -> np.ndarray:
        R, om = s[0:9].reshape(3, 3), s[9:12]
        sk = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
        return np.concatenate([(R @ sk).ravel(), (tau - np.cross(om, Jd * om) - D * om) / Jd])

    s0 = np.concatenate([np.eye(3).ravel(), x[IOMEGA : IOMEGA + 3]])
    ref = solve_ivp(rhs, (0.0, 3.0), s0, method="DOP853", rtol=1e-12, atol=1e-13)
    cmd = np.array([(p.M + p.m) * p.g, *tau, -p.m * p.g])
    run(x, cmd, p.to_array(), make_env(), 3000)
    R_ref, om_ref = ref.y[0:9, -1].reshape(3, 3), ref.y[9:12, -1]
    assert np.max(np.abs(quat_to_R(*x[IQW : IQW + 4]) - R_ref)) < 1e-8
    assert np.max(np.abs(x[IOMEGA : IOMEGA + 3] - om_ref)) < 1e-8


def test_torque_free_rotation_conserves_energy_and_world_angular_momentum() -> None:
    """tau = 0, D_Omega = 0: 1/2 Omega^T J Omega and R J Omega stay constant (tumbling body)."""
    p = PlantParams(J=(0.01, 0.02, 0.03), D_Omega=(0.0, 0.0, 0.0))
    Jd = np.asarray(p.J)
    x = initial_state(np.array([0.0, 0.0, 50.0, 1.0]))
    x[IOMEGA : IOMEGA + 3] = [0.05, 4.0, 0.05]  # near the intermediate axis: it flips
    cmd = np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, -p.m * p.g])

    def invariants(s: np.ndarray) -> tuple[float, np.ndarray]:
        om = s[IOMEGA : IOMEGA + 3]
        return 0.5 * float(om @ (Jd * om)), quat_to_R(*s[IQW : IQW + 4]) @ (Jd * om)

    k0, L0 = invariants(x)
    pa, env = p.to_array(), make_env()
    om_y = []
    for _ in range(100):
        run(x, cmd, pa, env, 100)
        k, L = invariants(x)
        assert abs(k - k0) < 1e-8 * k0
        assert np.linalg.norm(L - L0) < 1e-8 * np.linalg.norm(L0)
        om_y.append(x[IOMEGA + 1])
    assert min(om_y) < 0.0 < max(om_y)  # the body really tumbled (Omega_y changed sign)


# ---------------------------------------------------------------------------------------------
# Spool end stops and slack


def test_reeling_out_hard_stops_at_l_max() -> None:
    """Reeling out against l_max: l never exceeds l_max, FLAG_END_STOP, the stop carries m g."""
    p = PlantParams(l_max=2.0, **NO_DRAG)
    x = initial_state(np.array([0.0, 0.0, 10.0, 1.8]))
    cmd = hover_cmd(p, f_l_scale=0.2)
    pa, env = p.to_array(), make_env()
    seen = 0
    for _ in range(1500):
        flags, tension, _ = run(x, cmd, pa, env, 1)
        assert x[3] <= p.l_max
        seen |= flags
    assert seen & dyn.FLAG_END_STOP
    assert not seen & dyn.FLAG_SLACK
    assert x[3] == p.l_max
    assert x[9] == 0.0
    assert tension == pytest.approx(p.m * p.g, rel=1e-9)


def test_reeling_in_hard_stops_at_l_min() -> None:
    """Reeling in against l_min: l never drops below l_min and FLAG_END_STOP is raised."""
    p = PlantParams(l_min=0.5, **NO_DRAG)
    x = initial_state(np.array([0.0, 0.0, 10.0, 0.8]))
    cmd = hover_cmd(p, f_l_scale=3.0)
    pa, env = p.to_array(), make_env()
    flags, _, _ = run(x, cmd, pa, env, 10)
    assert flags == 0  # not there yet
    seen = 0
    for _ in range(1000):
        flags, _, _ = run(x, cmd, pa, env, 1)
        assert x[3] >= p.l_min
        seen |= flags
    assert seen & dyn.FLAG_END_STOP
    assert x[3] == p.l_min


def test_end_stop_impact_conserves_total_linear_momentum() -> None:
    """The stop is internal (spool on the quadrotor): hitting it cannot change total momentum."""
    p = PlantParams(l_max=2.0, **NO_DRAG)
    x = initial_state(np.array([0.0, 0.0, 10.0, 1.8]))
    cmd = hover_cmd(p, f_l_scale=0.2)  # net external force zero: momentum stays zero
    pa, env = p.to_array(), make_env()
    hit = False
    for _ in range(1500):
        flags, _, _ = run(x, cmd, pa, env, 1)
        hit = hit or bool(flags & dyn.FLAG_END_STOP)
        P = linear_momentum(x, p)
        assert np.linalg.norm(P) < 1e-9, f"P = {P} after the stop (l_dot before it was cut)"
    assert hit


def test_end_stop_tension_includes_the_stop_reaction_at_every_step() -> None:
    """While the spool rests on l_max with a swinging payload the tension reads ~ m g each step."""
    l = 1.0
    p = PlantParams(l_max=l, **NO_DRAG)
    x = initial_state(np.array([0.0, 0.0, 10.0, l]), (np.deg2rad(1.0), 0.0))
    cmd = hover_cmd(p, f_l_scale=0.99)
    pa, env = p.to_array(), make_env()
    bad = []
    for k in range(1000):
        flags, tension, _ = run(x, cmd, pa, env, 1)
        assert flags & dyn.FLAG_END_STOP
        if abs(tension / (p.m * p.g) - 1.0) > 1e-3:
            bad.append((k + 1, tension / (p.m * p.g), x[9]))
    assert not bad, f"{len(bad)} steps with tension/(m g) off by > 1e-3, first {bad[:3]}"


def test_pushing_cable_is_flagged_slack() -> None:
    """f_l = +5 N (pushing) makes the tension negative and raises FLAG_SLACK; hover does not."""
    p = PlantParams()
    x = initial_state(np.array([0.0, 0.0, 10.0, 1.0]))
    pa, env = p.to_array(), make_env()
    flags, tension, _ = run(x.copy(), hover_cmd(p), pa, env, 10)
    assert not flags & dyn.FLAG_SLACK
    assert tension > 0.0
    cmd = hover_cmd(p)
    cmd[4] = 5.0
    flags, tension, _ = run(x, cmd, pa, env, 10)
    assert flags & dyn.FLAG_SLACK
    assert tension < 0.0
    assert tension == pytest.approx(p.d_l * x[9] - 5.0, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Released payload and touchdown


def ballistic(
    p: PlantParams, p0: np.ndarray, v0: np.ndarray, t: float, wind: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closed form of m v' = -m g e3 - d_p (v - w)."""
    k = p.d_p / p.m
    v_inf = wind - p.g / k * np.array([0.0, 0.0, 1.0])
    decay = np.exp(-k * t)
    v = v_inf + (v0 - v_inf) * decay
    pos = p0 + v_inf * t + (v0 - v_inf) * (1.0 - decay) / k
    return pos, v


def released_state(p0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    x = initial_state(np.array([0.0, 0.0, 12.0, 1.0]))
    x[PAYLOAD_MODE] = PAYLOAD_FREE
    x[IP_PAYLOAD : IP_PAYLOAD + 3] = p0
    x[IV_PAYLOAD : IV_PAYLOAD + 3] = v0
    return x


@pytest.mark.parametrize("wind", [(0.0, 0.0, 0.0), (1.5, -0.5, 0.3)])
def test_released_payload_flies_ballistically_with_linear_drag(wind: tuple) -> None:
    """A released payload follows m v' = -m g e3 - d_p (v - w) (closed form) to 1e-8."""
    p = PlantParams(d_p=0.3)
    w = np.array(wind)
    p0, v0 = np.array([0.2, -0.1, 11.0]), np.array([1.0, -0.5, 2.0])
    x = released_state(p0, v0)
    cmd = np.array([p.M * p.g, 0.0, 0.0, 0.0, 0.0])
    pa, env = p.to_array(), make_env(wind=wind)
    for k in range(1, 11):
        flags, tension, _ = run(x, cmd, pa, env, 100)
        assert flags == 0
        assert np.isnan(tension)
        pos, v = ballistic(p, p0, v0, k * 0.1, w)
        assert np.max(np.abs(x[IP_PAYLOAD : IP_PAYLOAD + 3] - pos)) < 1e-8
        assert np.max(np.abs(x[IV_PAYLOAD : IV_PAYLOAD + 3] - v)) < 1e-8
        assert x[PAYLOAD_MODE] == PAYLOAD_FREE


def test_quadrotor_alone_hovers_at_its_own_weight_after_release() -> None:
    """Without the payload the quadrotor is in equilibrium at f = M g."""
    p = PlantParams()
    x = released_state(np.array([0.0, 0.0, 11.0]), np.zeros(3))
    x0 = x.copy()
    run(x, np.array([p.M * p.g, 0.0, 0.0, 0.0, 0.0]), p.to_array(), make_env(), 1000)
    assert np.max(np.abs(x[0:12] - x0[0:12])) < 1e-12


def _first_step_below(p: PlantParams, p0, v0, surface) -> int:
    """First step k (end time k h) at which the closed-form payload height is <= surface(t)."""
    t = np.arange(1, 5001) * H
    z = np.array([ballistic(p, p0, v0, ti, np.zeros(3))[0][2] for ti in t])
    below = np.nonzero(z <= surface(t))[0]
    assert below.size > 0
    k = int(below[0]) + 1
    gap = abs(z[k - 1] - surface(t[k - 1]))
    assert gap > 1e-7  # not a borderline step: the flag step is unambiguous
    return k


def test_touchdown_on_a_moving_platform() -> None:
    """Touchdown in the footprint: right offset and relative velocity, then rides along."""
    p = PlantParams(d_p=0.2)
    plat, plat_v, half = np.array([1.0, 0.5, 0.4]), np.array([0.6, -0.3, 0.0]), (0.4, 0.3)
    p0, v0 = np.array([1.1, 0.4, 2.0]), np.array([0.5, -0.2, 0.0])
    k = _first_step_below(p, p0, v0, lambda t: plat[2] + plat_v[2] * t)
    x = released_state(p0, v0)
    env = make_env(ground=0.0, plat=tuple(plat), plat_v=tuple(plat_v), half=half)
    cmd = np.array([p.M * p.g, 0.0, 0.0, 0.0, 0.0])
    n = k + 200
    flags, _, td = run(x, cmd, p.to_array(), env, n)
    assert flags & dyn.FLAG_TOUCHDOWN_PLATFORM
    assert not flags & dyn.FLAG_TOUCHDOWN_GROUND
    pos, v = ballistic(p, p0, v0, k * H, np.zeros(3))
    plat_k = plat + plat_v * k * H
    assert np.max(np.abs(td[0:2] - (pos - plat_k)[0:2])) < 1e-8
    assert np.max(np.abs(td[2:5] - (v - plat_v))) < 1e-8
    assert abs(td[0]) < half[0] and abs(td[1]) < half[1]
    assert x[PAYLOAD_MODE] == PAYLOAD_ON_PLATFORM
    plat_n = plat + plat_v * n * H
    assert np.max(np.abs(x[IP_PAYLOAD : IP_PAYLOAD + 2] - plat_n[0:2] - td[0:2])) < 1e-9
    assert x[IP_PAYLOAD + 2] == pytest.approx(plat_n[2], abs=1e-12)
    assert np.max(np.abs(x[IV_PAYLOAD : IV_PAYLOAD + 3] - plat_v)) < 1e-12


def test_touchdown_outside_the_footprint_lands_on_the_ground() -> None:
    """A payload falling beside the platform passes its top height and lands on the ground."""
    p = PlantParams(d_p=0.2)
    plat, half = np.array([1.0, 0.5, 0.4]), (0.4, 0.3)
    p0, v0 = np.array([2.0, 0.5, 2.0]), np.array([0.3, 0.0, 0.0])  # x beyond 1.0 + 0.4
    k = _first_step_below(p, p0, v0, lambda t: 0.0 * t)
    x = released_state(p0, v0)
    env = make_env(ground=0.0, plat=tuple(plat), half=half)
    flags, _, td = run(x, np.array([p.M * p.g, 0, 0, 0, 0.0]), p.to_array(), env, k + 50)
    assert flags & dyn.FLAG_TOUCHDOWN_GROUND
    assert not flags & dyn.FLAG_TOUCHDOWN_PLATFORM
    pos, v = ballistic(p, p0, v0, k * H, np.zeros(3))
    assert np.max(np.abs(td[0:2] - (pos - plat)[0:2])) < 1e-8
    assert np.max(np.abs(td[2:5] - v)) < 1e-8
    assert x[PAYLOAD_MODE] == PAYLOAD_ON_GROUND
    assert x[IP_PAYLOAD + 2] == 0.0
    assert np.all(x[IV_PAYLOAD : IV_PAYLOAD + 3] == 0.0)


@pytest.mark.parametrize("over_platform", [False, True])
def test_attached_payload_reaching_the_ground_or_platform_is_flagged(over_platform: bool) -> None:
    """An attached payload reaching ground or platform top flags contact at that step only."""
    p = PlantParams(**NO_DRAG)
    x = initial_state(np.array([0.0, 0.0, 3.0, 1.0]))
    surface = 0.6 if over_platform else 0.0
    half = (0.5, 0.5) if over_platform else (0.0, 0.0)
    env = make_env(ground=0.0, plat=(0.1, -0.1, 0.6), half=half)
    # f = 0, f_l = 0: the whole system falls freely from rest, z_p(t) = 2 - g t^2 / 2.
    t_hit = np.sqrt(2.0 * (2.0 - surface) / p.g)
    k_hit = int(np.ceil(t_hit / H))
    assert min(abs(k_hit * H - t_hit), abs((k_hit - 1) * H - t_hit)) > 1e-6
    pa, cmd = p.to_array(), np.zeros(5)
    flags, _, _ = run(x, cmd, pa, env, k_hit - 1)
    assert not flags & dyn.FLAG_CONTACT_ATTACHED
    flags, _, _ = run(x, cmd, pa, env, 1)
    assert flags & dyn.FLAG_CONTACT_ATTACHED
    assert not flags & (dyn.FLAG_TOUCHDOWN_GROUND | dyn.FLAG_TOUCHDOWN_PLATFORM)
    assert x[PAYLOAD_MODE] == PAYLOAD_ON_CABLE
