"""Scenario files: TOML, one per paper setup (and users' own), loaded into a validated record.

Loading rejects unknown keys and bad values with ONE line naming the file, the key and the bound
(``ScenarioError``). The trajectory is built and checked against Property 2 at load time.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from hil.control.config import AttitudeGains, ControllerConfig, OutputLimits
from hil.errors import UserError
from hil.model.disturbances import Gust, Impulse
from hil.model.params import ParamError, PlantParams, Px4Params
from hil.model.rotors import RotorParams
from hil.model.winch import WinchError, WinchParams
from hil.records import check_value, describe, record_from_mapping
from hil.trajectory import (
    CompositeTrajectory,
    LogCoshTrajectory,
    MinSnapTrajectory,
    TrajectoryError,
    check_property2,
)

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


class ScenarioError(UserError, ValueError):
    """A scenario file is missing, unreadable or invalid; the message is one line."""


@dataclass(frozen=True)
class SimSettings:
    """Rates of the lockstep simulator: plant RK4 step, controller (ZOH), recording."""

    plant_hz: float = 1000.0
    control_hz: float = 100.0
    record_hz: float = 100.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("plant_hz", "control_hz", "record_hz"):
            if not getattr(self, name) > 0:
                raise ParamError(f"{name}: must be > 0, got {getattr(self, name)}")
        ratio = self.plant_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ParamError(f"plant_hz/control_hz: must be a whole number >= 1, got {ratio:g}")
        rec = self.plant_hz / self.record_hz
        if abs(rec - round(rec)) > 1e-9 or self.record_hz > self.plant_hz:
            raise ParamError(f"plant_hz/record_hz: must be a whole number >= 1, got {rec:g}")
        if self.record_hz % self.control_hz and self.control_hz % self.record_hz:
            raise ParamError(
                f"record_hz: must be a multiple or divisor of control_hz, got {self.record_hz:g}"
            )


@dataclass(frozen=True)
class SensorSettings:
    """Motion-capture model: rate, latency, white position noise (std, m) per marker, and the
    feed's way to the onboard computer (per-frame jitter, lost frames, the network hop).

    Rates are derived from the positions by a first-order filtered difference with time constant
    ``rate_filter_s`` (a documented smoothing differentiator). Attitude and body rates are taken
    from the autopilot's estimate, exact here.

    The feed as the paper's hardware had it (Qualisys over WiFi to the onboard Raspberry Pi);
    each of these is 0 (off) by default, and with all of them 0 a flight is the flight without
    them, to the bit. Frame k, captured at t_k, arrives at ``t_k + d_k`` with
    ``d_k = latency_s + network_latency_s + jitter_s * u1 + network_jitter_s * u2``:

    * ``jitter_s``: the capture-to-output delay's random part per frame, uniform on
      ``[0, jitter_s]`` (choice: bounded, so that the largest delay is known; u1 uniform);
    * ``network_latency_s`` and ``network_jitter_s``: the hop to the onboard computer, a fixed
      part plus a uniform one on ``[0, network_jitter_s]`` (choice, as above; u2 uniform);
    * ``dropout``: the probability that a frame is lost on its way (never delivered, and not
      taken: the recorded measurement columns stay at the last frame taken).

    The stream is in order (choice: QTM's real-time stream over TCP delivers in order): a frame
    never overtakes an earlier one, it arrives at ``max(t_k + d_k, the arrival of the
    previous frame delivered)``. The onboard computer stamps a frame on arrival (the rate filter's
    dt is the time between arrivals, as the bench's emulator stamps frames when it publishes
    them). The per-frame draws (u1, u2 and the loss test, three uniform numbers per frame) come
    before the flight from a generator of their own (:func:`hil.sim.kernel.frame_delays`), so
    the noise's draws are those of a flight without them.
    """

    enabled: bool = False
    rate_hz: float = 200.0
    latency_s: float = 0.005
    noise_std_m: float = 0.0005
    rate_filter_s: float = 0.01
    jitter_s: float = 0.0
    dropout: float = 0.0
    network_latency_s: float = 0.0
    network_jitter_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ParamError(f"rate_hz: must be > 0, got {self.rate_hz}")
        if not self.latency_s < 1.0:
            raise ParamError(f"latency_s: must be < 1 s, got {self.latency_s}")
        if not self.latency_s >= 0:
            raise ParamError(f"latency_s: must be >= 0, got {self.latency_s}")
        if not self.noise_std_m >= 0:
            raise ParamError(f"noise_std_m: must be >= 0, got {self.noise_std_m}")
        if not self.rate_filter_s >= 0:
            raise ParamError(f"rate_filter_s: must be >= 0, got {self.rate_filter_s}")
        if not 0.0 <= self.dropout < 1.0:
            raise ParamError(f"dropout: must be a probability in [0, 1), got {self.dropout}")
        delays = ("jitter_s", "network_latency_s", "network_jitter_s")
        for name in delays:
            if not getattr(self, name) >= 0:
                raise ParamError(f"{name}: must be >= 0, got {getattr(self, name)}")
        total = self.latency_s + sum(getattr(self, name) for name in delays)
        if not total < 1.0:  # named by the key that takes the sum (in this order) to 1 s
            part = self.latency_s
            for name in delays:
                part += getattr(self, name)
                if not part < 1.0:
                    break
            raise ParamError(
                f"{name}: a frame's largest delay (latency_s + jitter_s + network_latency_s + "
                f"network_jitter_s) must be < 1 s, got {total:g} s"
            )


@dataclass(frozen=True)
class PlatformSettings:
    """The mobile platform: footprint s_mx x s_my (m), top surface height (m). With
    ``follow_trajectory`` it moves under the quadrotor's x-y reference (Exp II)."""

    enabled: bool = False
    size: tuple[float, float] = (0.4, 0.4)
    height: float = 0.2
    follow_trajectory: bool = True
    position: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if len(self.size) != 2 or min(self.size) <= 0:
            raise ParamError(f"size: expected two numbers > 0, got {list(self.size)}")
        if not self.height >= 0:
            raise ParamError(f"height: must be >= 0, got {self.height}")


@dataclass(frozen=True)
class ReleaseSettings:
    """Algorithm 1: release when 0 < z_p - z_m <= d_r and the payload is inside the footprint.

    Optional refusals (off with 0): no release while the swing exceeds ``max_swing_deg`` or the
    payload-platform speed exceeds ``max_relative_speed``; no release before ``earliest_s``.
    """

    enabled: bool = False
    d_r: float = 0.12
    max_swing_deg: float = 0.0
    max_relative_speed: float = 0.0
    earliest_s: float = 0.0

    def __post_init__(self) -> None:
        if not self.d_r > 0:
            raise ParamError(f"d_r: must be > 0, got {self.d_r}")
        for name in ("max_swing_deg", "max_relative_speed", "earliest_s"):
            if not getattr(self, name) >= 0:
                raise ParamError(f"{name}: must be >= 0, got {getattr(self, name)}")


CAMPAIGN_PROBABILITIES = (
    "landing_probability",
    "success_probability",
    "complete_probability",
    "failure_probability",
)


@dataclass(frozen=True)
class AcceptanceSettings:
    """Criteria of ``hil accept`` (the [acceptance] table). Defaults follow the paper's claims:
    the proposed controller swings less than the PD and LQR baselines (Table II), tracks within
    the range of Table III and settles on p_d. A limit of 0 switches its criterion off."""

    swing_max_ratio: float = 1.0  # candidate max |theta| <= ratio * best baseline's
    swing_rms_ratio: float = 1.0  # candidate RMS theta <= ratio * best baseline's
    tracking_max_m: float = 0.25  # every max |e_k| (Table III: 0.20 m)
    tracking_rms_m: float = 0.08  # every RMS e_k (Table III: 0.06 m)
    final_error_m: float = 0.02  # |alpha - p_d| at the end, every axis
    require_landing: bool = False  # payload released and on the platform
    forbid_safety_events: bool = True  # no slack cable, end stop, run stop
    # A campaign's (``hil accept --campaign``; its spec's [acceptance] table adds to these and
    # overrides them): a probability at least (failure: at most) this, at ``confidence``
    landing_probability: float | None = None
    success_probability: float | None = None
    complete_probability: float | None = None
    failure_probability: float | None = None
    confidence: float = 0.95

    def __post_init__(self) -> None:
        for name in ("swing_max_ratio", "swing_rms_ratio", "tracking_max_m", "tracking_rms_m",
                     "final_error_m"):  # fmt: skip
            if not getattr(self, name) >= 0:
                raise ParamError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in CAMPAIGN_PROBABILITIES:
            value = getattr(self, name)
            if value is not None and not 0.0 <= value <= 1.0:
                raise ParamError(f"{name}: must be a probability in [0, 1], got {value}")
        if not 0.5 <= self.confidence < 1.0:
            raise ParamError(f"confidence: must be in [0.5, 1), got {self.confidence}")

    def campaign_criteria(self) -> dict[str, float]:
        """The statistical criteria set here (for a campaign of this scenario)."""
        out = {n: getattr(self, n) for n in CAMPAIGN_PROBABILITIES if getattr(self, n) is not None}
        return {**out, "confidence": self.confidence} if out else {}


@dataclass(frozen=True)
class Scenario:
    """Everything one flight needs: plant, controller gains, trajectory, disturbances, mission."""

    name: str
    description: str
    duration_s: float
    plant: PlantParams
    model: PlantParams
    trajectory: LogCoshTrajectory | CompositeTrajectory
    controllers: dict[str, ControllerConfig]
    default_controller: str
    attitude: AttitudeGains
    limits: OutputLimits
    sim: SimSettings
    sensor: SensorSettings
    platform: PlatformSettings
    release: ReleaseSettings
    acceptance: AcceptanceSettings = field(default_factory=AcceptanceSettings)
    px4: Px4Params = field(default_factory=Px4Params)  # the PX4 thrust mapping, Section IV-B
    rotors: RotorParams = field(default_factory=RotorParams)  # thrust curve, motor lag (off)
    impulses: tuple[Impulse, ...] = ()
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple[Gust, ...] = ()
    ground_z: float = 0.0
    paper_ref: str = ""
    source_path: str = ""
    source_text: str = field(default="", repr=False)
    raw: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def p0(self) -> np.ndarray:
        return np.asarray(self.raw["trajectory"]["p0"], dtype=float)

    @property
    def p_d(self) -> np.ndarray:
        return np.asarray(self.trajectory.final, dtype=float)

    def sha256(self) -> str:
        """Hash of the scenario text (for caches keyed by scenario)."""
        return hashlib.sha256(self.source_text.encode()).hexdigest()


# ---------------------------------------------------------------------------------------------

# The tables that are records: their keys are the record's fields (one declaration).
_RECORDS: dict[str, type] = {
    "attitude": AttitudeGains,
    "limits": OutputLimits,
    "sim": SimSettings,
    "sensor": SensorSettings,
    "platform": PlatformSettings,
    "release": ReleaseSettings,
    "acceptance": AcceptanceSettings,
    "px4": Px4Params,
    "rotors": RotorParams,
}
_SECTIONS: dict[str, set[str]] = {
    "scenario": {"name", "description", "duration_s", "paper", "default_controller", "ground_z"},
    "plant": set(),  # PlantParams fields, checked by PlantParams.from_dict
    "winch": set(),  # WinchParams fields (hil.model.winch), checked by WinchParams.from_dict
    "model": {"M", "m", "g", "J"},
    "trajectory": {
        "kind",
        "p0",
        "pd",
        "v_bar",
        "a_bar",
        "zeta",
        "waypoints_xy",
        "segment_times",
        "mean_speed",
        "v_bar_xy",
        "a_bar_xy",
        "start_s",
    },
    "controller": {"adaptive", "pd", "lqr"},
    "disturbance": {"impulse"},
    "wind": {"velocity", "gust"},
    **{name: {f.name for f in fields(cls)} for name, cls in _RECORDS.items()},
}
# The [scenario] table's keys and their types (check_value annotations)
_HEAD_TYPES: dict[str, Any] = {
    "name": str,
    "description": str,
    "duration_s": float,
    "paper": str,
    "default_controller": str,
    "ground_z": float,
}
_CONTROLLER_KEYS = {"K_p", "K_d", "K_theta", "K_theta_dot", "Gamma", "omega_hat0"}


def _check_keys(where: str, table: Any, known: set[str]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ParamError(f"{where}: expected a table, got {type(table).__name__}")
    for key in table:
        if key not in known:
            raise ParamError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(known))})")
    return table


def _vec(table: dict[str, Any], key: str, n: int, where: str) -> np.ndarray:
    if key not in table:
        raise ParamError(f"{where}.{key}: missing")
    arr = np.asarray(table[key], dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ParamError(f"{where}.{key}: expected {n} finite numbers, got {table[key]!r}")
    return arr


def _build_trajectory(
    tr: dict[str, Any], duration_s: float
) -> LogCoshTrajectory | CompositeTrajectory:
    kind = tr.get("kind", "logcosh")
    p0 = _vec(tr, "p0", 4, "trajectory")
    pd = _vec(tr, "pd", 4, "trajectory")
    v_bar = _vec(tr, "v_bar", 4, "trajectory")
    a_bar = _vec(tr, "a_bar", 4, "trajectory")
    zeta = _vec(tr, "zeta", 4, "trajectory")
    for name, arr in (("v_bar", v_bar), ("a_bar", a_bar), ("zeta", zeta)):
        if np.any(arr <= 0):
            raise ParamError(f"trajectory.{name}: every entry must be > 0, got {arr.tolist()}")
    if pd[3] < p0[3]:
        raise ParamError(
            f"trajectory.pd: l_d must not decrease (Property 2: l_d_dot >= 0), "
            f"got p0_l = {p0[3]} > pd_l = {pd[3]}"
        )
    logcosh = LogCoshTrajectory(p0, pd, v_bar, a_bar, zeta)
    if kind == "logcosh":
        return logcosh
    if kind != "minsnap":
        raise ParamError(f"trajectory.kind: must be 'logcosh' or 'minsnap', got {kind!r}")
    if "waypoints_xy" not in tr:
        raise ParamError("trajectory.waypoints_xy: missing (needed for kind = 'minsnap')")
    wps = np.asarray(tr["waypoints_xy"], dtype=float)
    if wps.ndim != 2 or wps.shape[1] != 2 or wps.shape[0] < 2:
        raise ParamError(
            f"trajectory.waypoints_xy: expected a list of [x, y] pairs, got {wps.tolist()}"
        )
    seg = tr.get("segment_times")
    minsnap = MinSnapTrajectory(
        wps,
        segment_times=None if seg is None else np.asarray(seg, dtype=float),
        mean_speed=None if seg is not None else float(tr.get("mean_speed", 0.5)),
        t0=float(tr.get("start_s", 0.0)),
    )
    if np.max(np.abs(wps[0] - p0[0:2])) > 1e-9 or np.max(np.abs(wps[-1] - pd[0:2])) > 1e-9:
        raise ParamError(
            "trajectory.waypoints_xy: must start at p0[x, y] and end at pd[x, y], "
            f"got {wps[0].tolist()} ... {wps[-1].tolist()}"
        )
    zl = LogCoshTrajectory(p0[2:4], pd[2:4], v_bar[2:4], a_bar[2:4], zeta[2:4])
    return CompositeTrajectory(minsnap, zl)


def _check_cable_travel(plant: PlantParams, tr: dict[str, Any]) -> None:
    """The reference cable length l_d runs from p0 to pd (monotone, Property 2): both ends
    must lie inside the spool travel l_min < l < l_max of Assumption 1."""
    for key in ("p0", "pd"):
        l_d = float(tr[key][3])
        if not plant.l_min < l_d < plant.l_max:
            raise ParamError(
                f"trajectory.{key}: cable length {l_d:g} m outside the spool travel "
                f"plant.l_min = {plant.l_min:g} m < l < plant.l_max = {plant.l_max:g} m"
            )


def _controller_config(kind: str, table: dict[str, Any]) -> ControllerConfig:
    where = f"controller.{kind}"
    _check_keys(where, table, _CONTROLLER_KEYS)
    for key in ("K_p", "K_d"):
        if key not in table:
            raise ParamError(f"{where}.{key}: missing")
    try:
        return ControllerConfig(kind=kind, **table)
    except ParamError as exc:
        raise ParamError(f"{where}.{exc}") from None
    except (TypeError, ValueError) as exc:
        raise ParamError(f"{where}: {exc}") from None


def _section(cls: type, table: Any, name: str) -> Any:
    """The record of table ``[name]`` (every failure one ParamError naming the key)."""
    _check_keys(name, table, _SECTIONS[name])
    try:
        return record_from_mapping(cls, table, name, ParamError)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ParamError):
            raise
        raise ParamError(f"{name}: {exc}") from None


def scenario_from_dict(data: dict[str, Any], source_path: str = "", text: str = "") -> Scenario:
    """Build and validate a Scenario from parsed TOML; raises ParamError / TrajectoryError."""
    for key in data:
        if key not in _SECTIONS:
            raise ParamError(f"unknown table [{key}] (known: {', '.join(sorted(_SECTIONS))})")
    head = _check_keys("scenario", data.get("scenario", {}), _SECTIONS["scenario"])
    for key, value in head.items():
        why = check_value(value, _HEAD_TYPES[key])
        if why:
            raise ParamError(f"scenario.{key}: expected {why}, got {describe(value)}")
    if "duration_s" not in head:
        raise ParamError("scenario.duration_s: missing")
    duration_s = float(head["duration_s"])
    if not (0 < duration_s < 3600):
        raise ParamError(f"scenario.duration_s: must be in (0, 3600) s, got {duration_s}")
    if "plant" not in data:
        raise ParamError(
            "[plant]: missing (the masses, cable travel and resistance coefficients of the "
            "vehicle; the bundled scenarios show every key)"
        )
    if not isinstance(data["plant"], dict):
        raise ParamError(f"plant: expected a table, got {describe(data['plant'])}")
    plant_table = dict(data["plant"])
    if "winch" in plant_table:
        raise ParamError("plant.winch: the winch has a table of its own, [winch]")
    winch_table = data.get("winch", {})
    if not isinstance(winch_table, dict):
        raise ParamError(f"winch: expected a table, got {winch_table!r}")
    try:
        plant_table["winch"] = WinchParams.from_dict(dict(winch_table))
    except WinchError as exc:
        raise ParamError(str(exc)) from None
    plant = PlantParams.from_dict(
        {k: (tuple(v) if isinstance(v, list) else v) for k, v in plant_table.items()},
        where="plant",
    )
    model_table = _check_keys("model", data.get("model", {}), _SECTIONS["model"])
    model = plant.replace(**model_table) if model_table else plant
    tr = _check_keys("trajectory", data.get("trajectory", {}), _SECTIONS["trajectory"])
    trajectory = _build_trajectory(tr, duration_s)
    _check_cable_travel(plant, tr)
    ctrl = _check_keys("controller", data.get("controller", {}), _SECTIONS["controller"])
    controllers = {kind: _controller_config(kind, table) for kind, table in ctrl.items()}
    if not controllers:
        raise ParamError("controller: at least one of [controller.adaptive|pd|lqr] is needed")
    default = head.get(
        "default_controller", "adaptive" if "adaptive" in controllers else next(iter(controllers))
    )
    if default not in controllers:
        raise ParamError(
            f"scenario.default_controller: {default!r} has no [controller.{default}] table"
        )
    att = _section(AttitudeGains, data.get("attitude", {}), "attitude")
    limits = _section(OutputLimits, data.get("limits", {}), "limits")
    sim = _section(SimSettings, data.get("sim", {}), "sim")
    sensor = _section(SensorSettings, data.get("sensor", {}), "sensor")
    platform = _section(PlatformSettings, data.get("platform", {}), "platform")
    frame_ratio = sim.plant_hz / sensor.rate_hz
    if abs(frame_ratio - round(frame_ratio)) > 1e-9 or frame_ratio < 1:
        raise ParamError(
            f"sensor.rate_hz: plant_hz / rate_hz must be a whole number >= 1, got {frame_ratio:g}"
        )
    release = _section(ReleaseSettings, data.get("release", {}), "release")
    acceptance_table = dict(data.get("acceptance", {}))
    if release.enabled:
        acceptance_table.setdefault("require_landing", True)
    acceptance = _section(AcceptanceSettings, acceptance_table, "acceptance")
    px4 = _section(Px4Params, data.get("px4", {}), "px4")
    rotors = _section(RotorParams, data.get("rotors", {}), "rotors")
    dist = _check_keys("disturbance", data.get("disturbance", {}), _SECTIONS["disturbance"])
    impulses = []
    for i, imp in enumerate(dist.get("impulse", [])):
        where = f"disturbance.impulse[{i}]"
        _check_keys(where, imp, {"target", "force", "start_s", "duration_s"})
        try:
            impulses.append(
                Impulse(
                    target=imp.get("target", ""),
                    force=tuple(float(v) for v in imp.get("force", ())),  # type: ignore[arg-type]
                    start_s=float(imp.get("start_s", -1)),
                    duration_s=float(imp.get("duration_s", 0)),
                )
            )
        except ParamError as exc:
            raise ParamError(f"{where}: {exc}") from None
    wind_t = _check_keys("wind", data.get("wind", {}), _SECTIONS["wind"])
    wind = tuple(_vec(wind_t, "velocity", 3, "wind")) if "velocity" in wind_t else (0.0, 0.0, 0.0)
    gusts = []
    for i, gust in enumerate(wind_t.get("gust", [])):
        where = f"wind.gust[{i}]"
        _check_keys(where, gust, {"peak", "start_s", "duration_s"})
        try:
            gusts.append(
                Gust(
                    peak=tuple(float(v) for v in gust.get("peak", ())),  # type: ignore[arg-type]
                    start_s=float(gust.get("start_s", 0)),
                    duration_s=float(gust.get("duration_s", 0)),
                )
            )
        except ParamError as exc:
            raise ParamError(f"{where}: {exc}") from None
    # Property 2 of the reference (stops a scenario that breaks it)
    v_lim = _vec(tr, "v_bar", 4, "trajectory").copy()
    a_lim = _vec(tr, "a_bar", 4, "trajectory").copy()
    if isinstance(trajectory, CompositeTrajectory):
        v_lim[0:2] = _vec(tr, "v_bar_xy", 2, "trajectory") if "v_bar_xy" in tr else (math.inf,) * 2
        a_lim[0:2] = _vec(tr, "a_bar_xy", 2, "trajectory") if "a_bar_xy" in tr else (math.inf,) * 2
    check_property2(trajectory, duration_s, v_lim, a_lim)
    return Scenario(
        name=str(head.get("name", Path(source_path).stem or "scenario")),
        description=str(head.get("description", "")),
        duration_s=duration_s,
        plant=plant,
        model=model,
        trajectory=trajectory,
        controllers=controllers,
        default_controller=default,
        attitude=att,
        limits=limits,
        sim=sim,
        sensor=sensor,
        platform=platform,
        release=release,
        acceptance=acceptance,
        px4=px4,
        rotors=rotors,
        impulses=tuple(impulses),
        wind=wind,
        gusts=tuple(gusts),
        ground_z=float(head.get("ground_z", 0.0)),
        paper_ref=str(head.get("paper", "")),
        source_path=source_path,
        source_text=text,
        raw=data,
    )


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A path as given, or the name of a bundled scenario (``exp1_t1`` or ``exp1_t1.toml``)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    for candidate in (SCENARIO_DIR / path.name, SCENARIO_DIR / f"{path.name}.toml"):
        if candidate.exists():
            return candidate
    raise ScenarioError(
        f"{name_or_path}: no such scenario file (bundled: {', '.join(bundled_scenarios())})"
    )


def bundled_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario file; every failure is one ScenarioError line naming it."""
    path = resolve_scenario_path(name_or_path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); a scenario is TOML"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    try:
        return scenario_from_dict(data, str(path), text)
    except (ParamError, TrajectoryError) as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{path}: bad value ({exc})") from None


def idealised(scenario: Scenario) -> Scenario:
    """``scenario`` with the plant's realistic actuator models off: the winch
    (:mod:`hil.model.winch`: f_l acts as commanded) and the rotors (:mod:`hil.model.rotors`: f
    and tau act as commanded). Everything else, the motion-capture model included, is kept."""
    plant = replace(scenario.plant, winch=replace(scenario.plant.winch, enabled=False))
    model = replace(scenario.model, winch=replace(scenario.model.winch, enabled=False))
    rotors = replace(scenario.rotors, enabled=False)
    return replace(scenario, plant=plant, model=model, rotors=rotors)
