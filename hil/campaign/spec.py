"""Campaign specs: a scenario, its controllers, N flights and distributions over scenario values.

A spec is a TOML file::

    [campaign]
    scenario = "exp2_landing"        # a bundled name or a path (relative to the spec)
    controllers = ["adaptive"]       # default: the scenario's default controller
    flights = 1000
    seed = 1

    [set]                            # optional: the same value on every flight
    "sensor.enabled" = true

    [vary]                           # a distribution per scenario value
    "plant.m" = { dist = "uniform", low = 0.12, high = 0.22 }
    "plant.d_alpha[0]" = { dist = "truncnormal", mean = 0.3, std = 0.1, low = 0.0, high = 1.0 }
    "wind[0]" = { dist = "normal", mean = 0.0, std = 0.5 }
    "sensor.latency_s" = { dist = "loguniform", low = 0.002, high = 0.02 }
    "platform.size[0]" = { dist = "choice", values = [0.4, 0.5], weights = [1, 3] }

    [[correlate]]                    # optional: Gaussian-copula correlation of two drawn values
    keys = ["plant.m", "plant.d_p"]
    rho = 0.6

    [acceptance]                     # optional: criteria of ``hil accept --campaign``
    landing_probability = 0.99       # lower confidence bound >= this
    confidence = 0.95

Paths name values of the scenario record: ``plant.m``, ``model.m``, ``plant.d_alpha[0]``,
``sensor.latency_s``, ``platform.size[1]``, ``release.d_r``, ``wind[0]`` (the wind velocity),
``gusts[0].peak[1]``, ``impulses[1].start_s``, ``winch.current_limit`` (``plant.winch.``
too), ``controller.adaptive.K_p[3]`` (``controllers.`` too), ``trajectory.pd[2]``,
``duration_s``, ``ground_z``; any table key of the scenario file
works as ``table.key``. A drawn value is written into the scenario's TOML and the scenario is
validated by the loader, so a value out of range is the loader's one-line error, named with the
flight and the path. The controller's model is the scenario's [model] table or, without one, the
plant itself: varying ``plant.m`` alone means a payload of known mass; hold ``model.m`` in [set]
for a payload the controller does not know.

Seeds (reproducible flight by flight): flight i's sensor-noise seed comes from
``SeedSequence(seed, spawn_key=(i, 0))`` and the uniform number behind each drawn value from
``SeedSequence(seed, spawn_key=(i, 1, hash(path)))``, so flight i is the same flight in a
campaign of any size, in any chunk, on any worker, and adding a varied value leaves the others'
draws as they were. Values come from the uniform numbers by the distributions' inverse CDF
(scipy.stats ``ppf``); correlated values through a Gaussian copula (normal scores mixed by the
Cholesky factor of the correlation matrix, so ``rho`` is the correlation of the normal scores).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import UserError
from hil.scenario.loader import Scenario, load_scenario


class CampaignError(UserError):
    """A campaign spec or table is missing, unreadable or invalid (one line, exit 2)."""


MAX_FLIGHTS = 10_000_000
_SPEC_KEYS = {
    "campaign": {"scenario", "controllers", "flights", "seed", "chunk", "name"},
    "set": None,
    "vary": None,
    "correlate": None,
    "acceptance": None,
}
_DIST_KEYS = {
    "uniform": {"low", "high"},
    "normal": {"mean", "std"},
    "truncnormal": {"mean", "std", "low", "high"},
    "loguniform": {"low", "high"},
    "choice": {"values", "weights"},
}
_DIST_ALIASES = {
    "truncated_normal": "truncnormal",
    "truncnorm": "truncnormal",
    "log_uniform": "loguniform",
    "log-uniform": "loguniform",
    "truncated-normal": "truncnormal",
}
U_MIN = 2.0**-54  # uniform numbers are kept in [U_MIN, 1 - U_MIN] (no infinite normal scores)


# --- distributions ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Distribution:
    """One varied value's distribution; :meth:`ppf` maps uniform numbers to values."""

    kind: str
    params: dict[str, Any]

    @classmethod
    def from_table(cls, where: str, table: Any) -> Distribution:
        if not isinstance(table, dict) or "dist" not in table:
            raise CampaignError(
                f"{where}: expected a table {{ dist = ..., ... }} "
                f"(dist one of {', '.join(sorted(_DIST_KEYS))}), got {table!r}"
            )
        kind = str(table["dist"]).lower()
        kind = _DIST_ALIASES.get(kind, kind)
        if kind not in _DIST_KEYS:
            raise CampaignError(
                f"{where}.dist: unknown distribution {table['dist']!r} "
                f"(known: {', '.join(sorted(_DIST_KEYS))})"
            )
        params = {k: v for k, v in table.items() if k != "dist"}
        known = _DIST_KEYS[kind]
        for key in params:
            if key not in known:
                raise CampaignError(
                    f"{where}: unknown key {key!r} for dist = {kind!r} "
                    f"(known: {', '.join(sorted(known))})"
                )
        required = known - {"weights"}
        for key in sorted(required):
            if key not in params:
                raise CampaignError(f"{where}.{key}: missing (needed by dist = {kind!r})")
        if kind == "choice":
            values = params["values"]
            if not isinstance(values, list) or not values:
                raise CampaignError(f"{where}.values: expected a non-empty list, got {values!r}")
            w = params.get("weights", [1.0] * len(values))
            try:
                wa = np.asarray(w, dtype=float)
            except (TypeError, ValueError):
                raise CampaignError(f"{where}.weights: expected numbers, got {w!r}") from None
            if wa.shape != (len(values),) or np.any(wa < 0) or not wa.sum() > 0:
                raise CampaignError(
                    f"{where}.weights: expected {len(values)} numbers >= 0 with a positive sum, "
                    f"got {w!r}"
                )
            params = {"values": list(values), "weights": (wa / wa.sum()).tolist()}
            return cls(kind, params)
        for key in params:
            v = params[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise CampaignError(f"{where}.{key}: expected a finite number, got {v!r}")
            params[key] = float(v)
        if kind in ("uniform", "loguniform", "truncnormal") and not params["low"] < params["high"]:
            raise CampaignError(
                f"{where}: need low < high, got low = {params['low']}, high = {params['high']}"
            )
        if kind == "loguniform" and not params["low"] > 0:
            raise CampaignError(f"{where}.low: must be > 0 for dist = 'loguniform'")
        if kind in ("normal", "truncnormal") and not params["std"] > 0:
            raise CampaignError(f"{where}.std: must be > 0, got {params['std']}")
        return cls(kind, params)

    @property
    def numeric(self) -> bool:
        if self.kind != "choice":
            return True
        return all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in self.params["values"]
        )

    def frozen(self) -> Any:
        """The scipy.stats frozen distribution (not for ``choice``)."""
        from scipy import stats

        p = self.params
        if self.kind == "uniform":
            return stats.uniform(loc=p["low"], scale=p["high"] - p["low"])
        if self.kind == "normal":
            return stats.norm(loc=p["mean"], scale=p["std"])
        if self.kind == "truncnormal":
            a = (p["low"] - p["mean"]) / p["std"]
            b = (p["high"] - p["mean"]) / p["std"]
            return stats.truncnorm(a, b, loc=p["mean"], scale=p["std"])
        if self.kind == "loguniform":
            return stats.loguniform(p["low"], p["high"])
        raise ValueError(f"no scipy distribution for {self.kind}")

    def ppf(self, u: np.ndarray) -> list[Any]:
        """Values at the uniform numbers ``u`` (inverse CDF; for ``choice`` the bin of u)."""
        if self.kind == "choice":
            cum = np.cumsum(self.params["weights"])
            idx = np.minimum(np.searchsorted(cum, u, side="right"), len(cum) - 1)
            return [self.params["values"][int(i)] for i in idx]
        return [float(v) for v in self.frozen().ppf(u)]

    def describe(self) -> str:
        p = self.params
        if self.kind == "choice":
            return f"choice of {p['values']}"
        args = ", ".join(f"{k} = {v:g}" for k, v in p.items())
        return f"{self.kind}({args})"


# --- paths into the scenario -----------------------------------------------------------------

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_RECORD_TABLES = ("plant", "model", "sensor", "platform", "release", "sim", "acceptance",
                  "attitude", "limits", "px4", "rotors")  # fmt: skip


def parse_path(path: str) -> list[str | int]:
    """``"plant.d_alpha[0]"`` -> ``["plant", "d_alpha", 0]``; ValueError if malformed."""
    out: list[str | int] = []
    for seg in path.split("."):
        m = _SEGMENT.match(seg.strip())
        if not m:
            raise ValueError(f"malformed path {path!r} (e.g. plant.m, plant.d_alpha[0], wind[0])")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return out


def toml_path(path: str) -> list[str | int]:
    """Where a record path lives in the scenario's TOML (``wind[0]`` -> wind.velocity[0] ...)."""
    p = parse_path(path)
    head = p[0]
    if head == "wind" and len(p) >= 2 and isinstance(p[1], int):
        return ["wind", "velocity", *p[1:]]
    if head == "gusts":
        return ["wind", "gust", *p[1:]]
    if head == "impulses":
        return ["disturbance", "impulse", *p[1:]]
    if head == "controllers":
        return ["controller", *p[1:]]
    if head == "plant" and len(p) >= 2 and p[1] == "winch":
        return ["winch", *p[2:]]
    if head in ("duration_s", "ground_z", "name", "description", "default_controller"):
        return ["scenario", *p]
    return p


def _record_value(scenario: Scenario, tp: Sequence[str | int]) -> Any:
    """The scenario record's current value at TOML path ``tp`` (defaults included)."""
    head = tp[0]
    obj: Any
    rest: Sequence[str | int]
    if head in _RECORD_TABLES:
        obj, rest = getattr(scenario, head), tp[1:]
    elif head == "winch":
        obj, rest = scenario.plant.winch, tp[1:]
    elif head == "scenario":
        obj, rest = scenario, tp[1:]
    elif head == "wind" and len(tp) >= 2 and tp[1] == "velocity":
        obj, rest = list(scenario.wind), tp[2:]
    elif head == "wind" and len(tp) >= 2 and tp[1] == "gust":
        obj, rest = list(scenario.gusts), tp[2:]
    elif head == "disturbance" and len(tp) >= 2 and tp[1] == "impulse":
        obj, rest = list(scenario.impulses), tp[2:]
    elif head == "controller" and len(tp) >= 2:
        obj, rest = scenario.controllers, tp[1:]
    else:
        raise KeyError(head)
    for seg in rest:
        if isinstance(seg, int):
            obj = list(np.asarray(obj).tolist()) if isinstance(obj, np.ndarray) else list(obj)
            obj = obj[seg]
        elif isinstance(obj, dict):
            obj = obj[seg]
        else:
            if not hasattr(obj, seg):
                raise KeyError(seg)
            obj = getattr(obj, seg)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    return obj


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def set_value(raw: dict[str, Any], scenario: Scenario, path: str, value: Any) -> None:
    """Write ``value`` at record path ``path`` into the scenario TOML dict ``raw`` (in place).

    Missing tables are created; a missing list is first filled from the record's current value
    (so ``plant.d_alpha[0]`` works on a scenario that leaves d_alpha at its default).
    KeyError / IndexError name what is not there.
    """
    tp = toml_path(path)
    node: Any = raw
    for depth, seg in enumerate(tp[:-1]):
        nxt = tp[depth + 1]
        if isinstance(seg, int):
            if not isinstance(node, list) or seg >= len(node):
                raise IndexError(f"index [{seg}] out of range")
            child = node[seg]
        else:
            if not isinstance(node, dict):
                raise KeyError(seg)
            child = node.get(seg)
            if child is None:
                if isinstance(nxt, int):
                    try:
                        child = _plain(_record_value(scenario, tp[: depth + 1]))
                    except (KeyError, IndexError, AttributeError):
                        raise KeyError(seg) from None
                    if not isinstance(child, list):
                        raise KeyError(seg)
                else:
                    child = {}
                node[seg] = child
        if isinstance(child, tuple):
            child = list(child)
            node[seg] = child
        node = child
    last = tp[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise IndexError(f"index [{last}] out of range (it has {len(node)} entries)")
        node[last] = value
    else:
        if not isinstance(node, dict):
            raise KeyError(last)
        node[last] = value


def current_value(scenario: Scenario, path: str) -> Any:
    """The base scenario's value at ``path`` (its TOML's, else the record's default)."""
    tp = toml_path(path)
    node: Any = scenario.raw
    try:
        for seg in tp:
            node = node[seg]
        return _plain(node)
    except (KeyError, IndexError, TypeError):
        return _plain(_record_value(scenario, tp))


# --- property-2 memo -------------------------------------------------------------------------


@contextlib.contextmanager
def _property2_memo(cache: dict[str, Any], key: str) -> Iterator[None]:
    """Run the loader with its Property 2 check (90 % of the load time) remembered by the
    trajectory table and duration: a campaign that does not vary them checks them once."""
    from hil.scenario import loader

    real = getattr(loader, "check_property2", None)
    if real is None:
        yield
        return

    def memo(*args: Any, **kwargs: Any) -> Any:
        if key not in cache:
            cache[key] = real(*args, **kwargs)
        return cache[key]

    loader.check_property2 = memo
    try:
        yield
    finally:
        loader.check_property2 = real


# --- the spec --------------------------------------------------------------------------------


@dataclass
class CampaignSpec:
    """A parsed, checked campaign spec (see the module docstring)."""

    name: str
    scenario: Scenario
    controllers: list[str]
    flights: int
    seed: int
    fixed: dict[str, Any] = field(default_factory=dict)
    vary: dict[str, Distribution] = field(default_factory=dict)
    correlations: list[tuple[str, str, float]] = field(default_factory=list)
    acceptance: dict[str, Any] = field(default_factory=dict)
    chunk: int = 0  # flights per kernel call (0: automatic)
    source_path: str = ""
    source_text: str = ""
    _p2: dict[str, Any] = field(default_factory=dict, repr=False)
    _chol: np.ndarray | None = field(default=None, repr=False)

    # ---- loading ------------------------------------------------------------------------------

    @classmethod
    def load(cls, path: str | Path, flights: int | None = None) -> CampaignSpec:
        p = Path(path)
        try:
            text = p.read_text()
        except FileNotFoundError:
            raise CampaignError(f"{p}: no such campaign spec") from None
        except OSError as exc:
            raise CampaignError(f"{p}: cannot read ({exc.strerror})") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CampaignError(f"{p}: not valid TOML ({exc})") from None
        return cls.from_dict(data, str(p), text, flights=flights)

    @classmethod
    def from_dict(
        cls,
        data: dict[str, Any],
        source_path: str = "",
        text: str = "",
        *,
        flights: int | None = None,
        scenario: Scenario | None = None,
    ) -> CampaignSpec:
        """Check a parsed spec; ``scenario`` given: use it instead of loading the named one
        (a table's embedded scenario)."""
        where = source_path or "campaign spec"
        for key in data:
            if key not in _SPEC_KEYS:
                raise CampaignError(
                    f"{where}: unknown table [{key}] (known: {', '.join(sorted(_SPEC_KEYS))})"
                )
        head = data.get("campaign")
        if not isinstance(head, dict):
            raise CampaignError(f"{where}: [campaign] table missing")
        for key in head:
            if key not in _SPEC_KEYS["campaign"]:  # type: ignore[operator]
                known = ", ".join(sorted(_SPEC_KEYS["campaign"] or ()))
                raise CampaignError(f"{where}: campaign.{key}: unknown key (known: {known})")
        if scenario is None:
            if "scenario" not in head:
                raise CampaignError(f"{where}: campaign.scenario: missing")
            name = str(head["scenario"])
            candidate = Path(source_path).parent / name if source_path else Path(name)
            try:
                scenario = load_scenario(candidate if candidate.is_file() else name)
            except Exception as exc:
                raise CampaignError(f"{where}: campaign.scenario: {exc}") from None
        n = head.get("flights", flights)
        if flights is not None:
            n = flights
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_FLIGHTS:
            raise CampaignError(
                f"{where}: campaign.flights: expected a whole number in [1, {MAX_FLIGHTS}], "
                f"got {n!r}"
            )
        seed = head.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise CampaignError(f"{where}: campaign.seed: expected a whole number >= 0")
        ctrls = head.get("controllers", [scenario.default_controller])
        if isinstance(ctrls, str):
            ctrls = [ctrls]
        if not isinstance(ctrls, list) or not ctrls:
            raise CampaignError(f"{where}: campaign.controllers: expected a list of names")
        for c in ctrls:
            if c not in scenario.controllers:
                raise CampaignError(
                    f"{where}: campaign.controllers: {c!r} is not a controller of scenario "
                    f"{scenario.name!r} (it has: {', '.join(scenario.controllers)})"
                )
        chunk = head.get("chunk", 0)
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 0:
            raise CampaignError(f"{where}: campaign.chunk: expected a whole number >= 0")
        fixed = data.get("set", {})
        vary_t = data.get("vary", {})
        for tname, table in (("set", fixed), ("vary", vary_t)):
            if not isinstance(table, dict):
                raise CampaignError(f'{where}: [{tname}] must be a table of "path" = ...')
        vary = {
            str(k): Distribution.from_table(f'{where}: vary."{k}"', v) for k, v in vary_t.items()
        }
        for k in vary:
            if k in fixed:
                raise CampaignError(f'{where}: "{k}" is both in [set] and in [vary]')
        spec = cls(
            name=str(head.get("name", Path(source_path).stem or scenario.name)),
            scenario=scenario,
            controllers=[str(c) for c in ctrls],
            flights=int(n),
            seed=int(seed),
            fixed=dict(fixed),
            vary=vary,
            acceptance=dict(data.get("acceptance", {})),
            chunk=int(chunk),
            source_path=source_path,
            source_text=text,
        )
        spec._parse_correlations(data.get("correlate", []), where)
        spec._check_paths(where)
        return spec

    def _parse_correlations(self, items: Any, where: str) -> None:
        if isinstance(items, dict):
            items = [items]
        if not isinstance(items, list):
            raise CampaignError(f"{where}: [[correlate]] must be tables of keys = [a, b], rho")
        keys = list(self.vary)
        for i, item in enumerate(items):
            w = f"{where}: correlate[{i}]"
            if not isinstance(item, dict) or set(item) != {"keys", "rho"}:
                raise CampaignError(f'{w}: expected keys = ["a", "b"] and rho = number')
            pair, rho = item["keys"], item["rho"]
            if not isinstance(pair, list) or len(pair) != 2 or pair[0] == pair[1]:
                raise CampaignError(f"{w}.keys: expected two different [vary] paths, got {pair!r}")
            for k in pair:
                if k not in self.vary:
                    raise CampaignError(f"{w}.keys: {k!r} is not in [vary]")
            if isinstance(rho, bool) or not isinstance(rho, int | float) or not -1 < rho < 1:
                raise CampaignError(f"{w}.rho: expected a number in (-1, 1), got {rho!r}")
            self.correlations.append((str(pair[0]), str(pair[1]), float(rho)))
        if self.correlations:
            c = np.eye(len(keys))
            for a, b, rho in self.correlations:
                ia, ib = keys.index(a), keys.index(b)
                c[ia, ib] = c[ib, ia] = rho
            try:
                self._chol = np.linalg.cholesky(c)
            except np.linalg.LinAlgError:
                raise CampaignError(
                    f"{where}: [[correlate]]: the correlations do not form a valid correlation "
                    "matrix (not positive definite)"
                ) from None

    def _check_paths(self, where: str) -> None:
        """Every path exists and takes a typical value (the distribution's median)."""
        for path, value in self.fixed.items():
            self._check_one(where, "set", path, value, self.scenario)
        with_set = self.scenario_at({}, where=f"{where}: [set]")
        for path, dist in self.vary.items():
            self._check_one(where, "vary", path, dist.ppf(np.array([0.5]))[0], with_set)
        if "sensor.enabled" not in self.vary and not with_set.sensor.enabled:
            sensor_keys = [k for k in self.vary if toml_path(k)[0] == "sensor"]
            if sensor_keys:
                raise CampaignError(
                    f'{where}: vary "{sensor_keys[0]}": the scenario\'s motion-capture model is '
                    'off; add "sensor.enabled" = true to [set]'
                )

    def _check_one(self, where: str, table: str, path: str, value: Any, base: Scenario) -> None:
        try:
            toml_path(path)
        except ValueError as exc:
            raise CampaignError(f'{where}: {table} "{path}": {exc}') from None
        try:
            current_value(base, path)
        except (KeyError, IndexError, AttributeError, TypeError):
            raise CampaignError(
                f'{where}: {table} "{path}": no such value in scenario {self.scenario.name!r}'
            ) from None
        self.scenario_at({path: value}, where=f'{where}: {table} "{path}" = {value!r}')

    # ---- flights --------------------------------------------------------------------------

    @property
    def keys(self) -> list[str]:
        return list(self.vary)

    @property
    def rows(self) -> int:
        """Rows of the table: one per flight and controller."""
        return self.flights * len(self.controllers)

    def flight_of(self, row: int) -> tuple[int, str]:
        """(flight, controller) of table row ``row``."""
        f, c = divmod(row, len(self.controllers))
        return f, self.controllers[c]

    def flight_seed(self, flight: int) -> int:
        """Sensor-noise seed of flight ``flight`` (63 bits)."""
        ss = np.random.SeedSequence(self.seed, spawn_key=(flight, 0))
        return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))

    def uniforms(self, flights: Sequence[int]) -> np.ndarray:
        """(len(flights), len(keys)) uniform numbers behind the drawn values (see module doc)."""
        keys = self.keys
        u = np.empty((len(flights), len(keys)))
        tags = [int.from_bytes(hashlib.sha256(k.encode()).digest()[:4], "little") for k in keys]
        for i, f in enumerate(flights):
            for j, tag in enumerate(tags):
                ss = np.random.SeedSequence(self.seed, spawn_key=(int(f), 1, tag))
                u[i, j] = np.random.Generator(np.random.PCG64(ss)).random()
        u = np.clip(u, U_MIN, 1.0 - U_MIN)
        if self._chol is not None:
            from scipy.stats import norm

            # z_c = L z row by row in a fixed order (a matrix product's summation order, and so
            # its last bits, would depend on how many flights are drawn together)
            z = norm.ppf(u)
            L = self._chol
            corr = {k for a, b, _ in self.correlations for k in (a, b)}
            for j, k in enumerate(keys):
                if k in corr:
                    zc = L[j, 0] * z[:, 0]
                    for m in range(1, j + 1):
                        zc = zc + L[j, m] * z[:, m]
                    u[:, j] = np.clip(norm.cdf(zc), U_MIN, 1.0 - U_MIN)
        return u

    def draw(self, flights: Sequence[int]) -> dict[str, list[Any]]:
        """The drawn values of the given flights, by path."""
        u = self.uniforms(flights)
        return {k: d.ppf(u[:, j]) for j, (k, d) in enumerate(self.vary.items())}

    def scenario_at(self, values: dict[str, Any], where: str | None = None) -> Scenario:
        """The base scenario with [set] and ``values`` applied, validated by the loader."""
        from hil.scenario.loader import scenario_from_dict

        raw = copy.deepcopy(self.scenario.raw)
        for path, value in {**self.fixed, **values}.items():
            try:
                set_value(raw, self.scenario, path, _plain(value))
            except (KeyError, IndexError, TypeError) as exc:
                raise CampaignError(
                    f"{where or self.source_path}: {path}: no such value in scenario "
                    f"{self.scenario.name!r} ({exc})"
                ) from None
        text = dumps_toml(raw)
        key = json.dumps(
            [raw.get("trajectory"), raw.get("scenario", {}).get("duration_s")],
            sort_keys=True,
            default=str,
        )
        try:
            with _property2_memo(self._p2, key):
                return scenario_from_dict(raw, self.scenario.source_path, text)
        except Exception as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise CampaignError(f"{where or self.source_path}: {msg}") from None

    def flight_scenarios(self, rows: Sequence[int]) -> tuple[list[Scenario], list[str], list[int],
                                                             dict[str, list[Any]]]:  # fmt: skip
        """Scenario, controller, seed and drawn values of each table row in ``rows``."""
        flights = [self.flight_of(r)[0] for r in rows]
        uniq = sorted(set(flights))
        values = self.draw(uniq)
        at = {f: i for i, f in enumerate(uniq)}
        built: dict[int, Scenario] = {}
        where = self.source_path or self.name
        for f in uniq:
            v = {k: values[k][at[f]] for k in self.keys}
            desc = ", ".join(f"{k} = {val!r}" for k, val in v.items())
            built[f] = self.scenario_at(v, where=f"{where}: flight {f} ({desc})")
        scenarios = [built[f] for f in flights]
        controllers = [self.flight_of(r)[1] for r in rows]
        seeds = [self.flight_seed(f) for f in flights]
        per_row = {k: [values[k][at[f]] for f in flights] for k in self.keys}
        return scenarios, controllers, seeds, per_row

    # ---- embedding --------------------------------------------------------------------------

    def to_metadata(self) -> dict[str, Any]:
        """What a table needs to re-fly any of its rows: the spec and the scenario's text."""
        from hil import __version__

        return {
            "format": 1,
            "name": self.name,
            "spec_path": self.source_path,
            "spec_toml": self.source_text,
            "flights": self.flights,
            "seed": self.seed,
            "controllers": self.controllers,
            "keys": self.keys,
            "scenario": self.scenario.name,
            "scenario_path": self.scenario.source_path,
            "scenario_toml": self.scenario.source_text,
            "version": __version__,
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, Any]) -> CampaignSpec:
        from hil.scenario.loader import scenario_from_dict

        try:
            sc_text = meta["scenario_toml"]
            scenario = scenario_from_dict(tomllib.loads(sc_text), meta["scenario_path"], sc_text)
            data = tomllib.loads(meta["spec_toml"])
        except Exception as exc:
            raise CampaignError(f"campaign table: embedded spec is invalid ({exc})") from None
        return cls.from_dict(
            data, meta.get("spec_path", ""), meta["spec_toml"],
            flights=int(meta["flights"]), scenario=scenario,
        )  # fmt: skip


# --- a small TOML writer (the drawn scenario is embedded in recordings as TOML) ----------------


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps_toml(data: dict[str, Any]) -> str:
    """TOML text of a scenario-like dict (tables, arrays of tables, plain values)."""
    lines: list[str] = []

    def table(prefix: str, t: dict[str, Any]) -> None:
        plain = {k: v for k, v in t.items() if not _is_table(v) and not _is_table_array(v)}
        subs = {k: v for k, v in t.items() if _is_table(v)}
        arrays = {k: v for k, v in t.items() if _is_table_array(v)}
        if prefix and (plain or not (subs or arrays)):
            lines.append(f"[{prefix}]")
        for k, v in plain.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        if plain or (prefix and not (subs or arrays)):
            lines.append("")
        for k, v in subs.items():
            table(f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k), v)
        for k, items in arrays.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            for item in items:
                lines.append(f"[[{name}]]")
                for ik, iv in item.items():
                    lines.append(f"{_toml_key(ik)} = {_toml_value(iv)}")
                lines.append("")

    table("", data)
    return "\n".join(lines).rstrip() + "\n"


def _is_table(v: Any) -> bool:
    return isinstance(v, dict)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
