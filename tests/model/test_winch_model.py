"""The winch in the plant (hil.model.winch): its inertia on the cable axis, its current and speed
limits and its friction, checked against an independent solve of (7), energy, and the servo's
datasheet limits; the scenario's [winch] table."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hil.model import PlantParams, initial_state, mass_matrix, total_energy
from hil.model import dynamics as dyn
from hil.model.dynamics import coriolis_matrix, gravity_vector
from hil.model.params import ParamError
from hil.model.winch import WinchParams
from hil.scenario import ScenarioError, load_scenario

NO_DRAG = {"d_alpha": (0.0, 0.0, 0.0, 0.0), "d_p": 0.0, "D_Omega": (0.0, 0.0, 0.0)}
FRICTIONLESS = {"viscous_friction": 0.0, "coulomb_friction": 0.0}
H_S = 0.001


def env(free: bool = False) -> np.ndarray:
    e = np.zeros(dyn.E_SIZE)
    e[dyn.E_GROUND_Z] = -np.inf
    e[dyn.E_WINCH_FREE] = 1.0 if free else 0.0
    return e


def fly(x: np.ndarray, cmd: np.ndarray, p: PlantParams, e: np.ndarray, steps: int) -> int:
    none = np.zeros((0, 7))
    flags, _, _ = dyn.advance(
        x, cmd, p.to_array(), e, H_S, steps, 0.0, none, np.zeros((0, 8)), np.zeros(3)
    )
    return int(flags)


def test_accelerations_equal_an_independent_solve_of_the_equations_of_motion() -> None:
    """q_ddot = M_c^-1 (Q - V_c q_dot - G) with the winch's J / r^2 on M_c's cable entry, the
    servo's force on l, no drag: the kernel's closed form (Sherman-Morrison) against numpy."""
    rng = np.random.default_rng(3)
    p = PlantParams(M=1.74, m=0.103, **NO_DRAG, winch=WinchParams(enabled=True, **FRICTIONLESS))
    for _ in range(20):
        q = np.array([*rng.normal(0, 1, 3), rng.uniform(0.3, 1.4), *rng.uniform(-0.6, 0.6, 2)])
        qd = rng.normal(0, 0.5, 6)
        qd[3] = rng.uniform(-0.05, 0.05)  # below the no-load speed: the current is as commanded
        x = initial_state(q[0:4], (q[4], q[5]))
        x[6:12] = qd
        f, f_l = 20.0, -1.0
        cmd = np.array([f, 0.0, 0.0, 0.0, f_l])
        dx = np.empty(dyn.STATE_SIZE)
        dyn._derivative_kernel(x, cmd, p.to_array(), env(), dx, np.empty(6))
        # independent: the servo's force is -K_t I / r for the Goal Current of f_l (friction 0)
        w = p.winch
        i_cmd = round(-f_l * w.spool_radius / w.torque_constant / w.current_step) * w.current_step
        f_w = -w.torque_constant * i_cmd / w.spool_radius
        Q = np.array([0.0, 0.0, f, f_w, 0.0, 0.0])  # level vehicle: thrust along z
        Mc = mass_matrix(q, p)
        expected = np.linalg.solve(Mc, Q - coriolis_matrix(q, qd, p) @ qd - gravity_vector(q, p))
        np.testing.assert_allclose(dx[6:12], expected, rtol=1e-9, atol=1e-9)
        assert Mc[3, 3] == pytest.approx(p.m + w.inertia / w.spool_radius**2)


def test_energy_is_conserved_with_the_torque_off_and_no_friction() -> None:
    """The spool turns freely with the cable: its kinetic energy 1/2 (J/r^2) l_dot^2 is part of
    the total, which no input and no drag leave unchanged while the payload swings and reels."""
    p = PlantParams(
        l_max=50.0, **NO_DRAG, winch=WinchParams(enabled=True, **FRICTIONLESS, friction_speed=1.0)
    )
    x = initial_state(np.array([0.0, 0.0, 50.0, 2.0]), (0.4, -0.3))
    x[6:12] = [0.2, -0.1, 0.0, 0.3, 0.5, -0.4]
    e0 = total_energy(x, p)
    cmd = np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, 0.0])
    cmd[0] = 0.0  # free fall of the whole system: no external work
    ls = []
    for _ in range(50):
        assert fly(x, cmd, p, env(free=True), 20) & dyn.FLAG_NONFINITE == 0
        ls.append(x[3])
        assert total_energy(x, p) == pytest.approx(e0, rel=1e-7, abs=1e-6)
    assert max(ls) - min(ls) > 0.05  # the cable really runs


@pytest.mark.parametrize("direction", [+1, -1], ids=["pay_out", "reel_in"])
def test_full_command_runs_the_cable_at_the_no_load_speed_and_no_faster(direction: int) -> None:
    scenario = load_scenario("exp1_t1")
    w = WinchParams(enabled=True)
    p = dataclasses.replace(scenario.plant, winch=w)
    x = initial_state(np.array([0.0, 0.0, 1.8, 0.8]))
    cmd = np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, direction * 50.0])  # far past the limit
    speeds, flags = [], 0
    for _ in range(200):  # 2 s (the travel is 0.05-1.5 m)
        flags |= fly(x, cmd, p, env(), 10)
        speeds.append(direction * x[9])
    speeds_a = np.asarray(speeds)
    v0 = w.no_load_cable_speed
    # an overhauling load (the payload's weight, paying out) drives the spool past its no-load
    # speed by its torque over the back-EMF's slope: r m g / (K_t I_stall / w_0) = 0.2 %
    assert speeds_a.max() <= 1.005 * v0, (speeds_a.max(), v0)
    assert speeds_a[100:].min() >= 0.95 * v0  # it does run at the limit
    assert flags & dyn.FLAG_WINCH_LIMIT  # and says so
    assert flags & dyn.FLAG_NONFINITE == 0


def test_hover_command_holds_the_payload() -> None:
    scenario = load_scenario("exp1_t1")
    p = dataclasses.replace(scenario.plant, winch=WinchParams(enabled=True))
    x = initial_state(np.array([0.0, 0.0, 1.8, 0.7]))
    cmd = np.array([(p.M + p.m) * p.g, 0.0, 0.0, 0.0, -p.m * p.g])
    flags = fly(x, cmd, p, env(), 3000)
    assert abs(x[3] - 0.7) < 0.005  # the Goal Current's 3.36 mA steps and friction: creep only
    assert flags & (dyn.FLAG_WINCH_LIMIT | dyn.FLAG_SLACK) == 0


def test_winch_off_is_the_plant_without_it() -> None:
    p = PlantParams()
    with pytest.raises(ParamError, match="winch"):
        PlantParams(winch={"inertia": -1.0})  # type: ignore[arg-type]
    assert not p.winch.enabled and mass_matrix(np.array([0, 0, 1, 1.0, 0.1, 0.2]), p)[3, 3] == p.m


def test_scenario_winch_table(tmp_path: Path) -> None:
    text = Path("scenarios/sim1_group1.toml").read_text()  # no [winch] table of its own
    assert "[winch]" not in text
    good = tmp_path / "w.toml"
    good.write_text(text + "\n[winch]\nenabled = true\ninertia = 1e-3\n")
    s = load_scenario(good)
    assert s.plant.winch.enabled and s.plant.winch.inertia == 1e-3
    for extra, message in (
        ("[winch]\nenabled = true\nspeed = 3.0\n", "winch: unknown key 'speed'"),
        ("[winch]\ninertia = true\n", "winch.inertia: expected a number, got true"),
        ("[winch]\nenabled = 1\n", "winch.enabled: expected true or false, got 1"),
        ("[winch]\nspool_radius = -0.01\n", "spool_radius: must be > 0"),
    ):
        bad = tmp_path / "bad.toml"
        bad.write_text(text + "\n" + extra)
        with pytest.raises(ScenarioError, match=message):
            load_scenario(bad)
