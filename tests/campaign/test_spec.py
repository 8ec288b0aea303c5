"""Campaign specs: distributions (moments against scipy), seeds, paths into the scenario."""

from __future__ import annotations

import tomllib
from typing import Any

import numpy as np
import pytest
from scipy import stats

from hil.campaign.spec import CampaignError, CampaignSpec, dumps_toml, toml_path
from hil.scenario import bundled_scenarios, load_scenario

N_DRAWS = 4000


def spec(vary: dict[str, Any], **extra: Any) -> CampaignSpec:
    data: dict[str, Any] = {
        "campaign": {"scenario": "exp2_landing", "flights": 10, "seed": 1, **extra.pop("head", {})},
        "vary": vary,
        **extra,
    }
    return CampaignSpec.from_dict(data, "test-spec.toml")


DISTS = {
    "plant.m": ({"dist": "uniform", "low": 0.12, "high": 0.22}, stats.uniform(0.12, 0.10)),
    "plant.d_p": ({"dist": "normal", "mean": 0.1, "std": 0.02}, stats.norm(0.1, 0.02)),
    "plant.d_alpha[0]": (
        {"dist": "truncnormal", "mean": 0.3, "std": 0.2, "low": 0.1, "high": 0.5},
        stats.truncnorm((0.1 - 0.3) / 0.2, (0.5 - 0.3) / 0.2, loc=0.3, scale=0.2),
    ),
    "plant.d_alpha[1]": (
        {"dist": "loguniform", "low": 0.01, "high": 1.0},
        stats.loguniform(0.01, 1.0),
    ),
}


@pytest.fixture(scope="module")
def drawn() -> tuple[CampaignSpec, dict[str, np.ndarray]]:
    s = spec(
        {k: v for k, (v, _) in DISTS.items()}
        | {"wind[0]": {"dist": "choice", "values": [0.0, 0.5, 1.0], "weights": [1, 2, 1]}}
    )
    values = s.draw(range(N_DRAWS))
    return s, {k: np.asarray(v, dtype=float) for k, v in values.items()}


@pytest.mark.parametrize("key", list(DISTS))
def test_distribution_moments(drawn: tuple[CampaignSpec, dict[str, np.ndarray]], key: str) -> None:
    """Sample mean and variance of each distribution agree with scipy's moments (5 standard
    errors), and the sample lies in the support."""
    _, values = drawn
    v = values[key]
    ref = DISTS[key][1]
    se_mean = ref.std() / np.sqrt(v.size)
    assert abs(v.mean() - ref.mean()) < 5 * se_mean
    # variance: standard error sqrt((mu4 - sigma^4) / n)
    mu4 = ref.expect(lambda x: (x - ref.mean()) ** 4)
    se_var = np.sqrt((mu4 - ref.var() ** 2) / v.size)
    assert abs(v.var(ddof=1) - ref.var()) < 5 * se_var
    lo, hi = ref.support()
    assert np.all((v >= lo) & (v <= hi))
    # and the whole shape: a Kolmogorov-Smirnov test does not reject
    assert stats.kstest(v, ref.cdf).pvalue > 1e-3


def test_choice_frequencies(drawn: tuple[CampaignSpec, dict[str, np.ndarray]]) -> None:
    v = drawn[1]["wind[0]"]
    freq = np.array([np.mean(v == x) for x in (0.0, 0.5, 1.0)])
    assert set(np.unique(v)) <= {0.0, 0.5, 1.0}
    np.testing.assert_allclose(freq, [0.25, 0.5, 0.25], atol=5 * np.sqrt(0.25 / N_DRAWS))


def test_correlated_values() -> None:
    """Gaussian copula: two normal values get the spec's correlation, the marginals stay."""
    s = spec(
        {
            "wind[0]": {"dist": "normal", "mean": 0.0, "std": 1.0},
            "wind[1]": {"dist": "normal", "mean": 2.0, "std": 0.5},
            "plant.m": {"dist": "uniform", "low": 0.12, "high": 0.22},
        },
        correlate=[{"keys": ["wind[0]", "wind[1]"], "rho": 0.7}],
    )
    v = s.draw(range(N_DRAWS))
    a, b, m = (np.asarray(v[k]) for k in ("wind[0]", "wind[1]", "plant.m"))
    assert abs(np.corrcoef(a, b)[0, 1] - 0.7) < 0.03
    assert abs(np.corrcoef(a, m)[0, 1]) < 0.06
    assert abs(b.mean() - 2.0) < 5 * 0.5 / np.sqrt(N_DRAWS)
    assert abs(b.std() - 0.5) < 0.03


def test_seeds_reproduce_flight_by_flight() -> None:
    """Flight i draws the same values and seed whatever the campaign's size, the flights asked
    for and their order; another seed draws others; a new varied value leaves the rest."""
    vary = {"plant.m": {"dist": "uniform", "low": 0.12, "high": 0.22}}
    a = spec(vary)
    big = spec(vary, head={"flights": 5000})
    assert a.draw([3, 7]) == {
        "plant.m": [big.draw([7, 3])["plant.m"][1], big.draw([7])["plant.m"][0]]
    }
    assert a.flight_seed(7) == big.flight_seed(7) != a.flight_seed(8)
    # to the bit, every distribution, correlated ones too, alone or among many
    every = spec(
        {k: v for k, (v, _) in DISTS.items()}
        | {"wind[0]": {"dist": "choice", "values": [0.0, 0.5, 1.0]},
           "wind[1]": {"dist": "normal", "mean": 0.0, "std": 1.0}},
        correlate=[{"keys": ["wind[1]", "plant.d_p"], "rho": 0.5},
                   {"keys": ["plant.m", "plant.d_alpha[1]"], "rho": -0.3}],
    )  # fmt: skip
    together = every.draw(range(300))
    for f in (0, 13, 299):
        assert {k: [v[f]] for k, v in together.items()} == every.draw([f])
    other = spec(vary, head={"seed": 2})
    assert other.draw([3]) != a.draw([3])
    more = spec(vary | {"wind[0]": {"dist": "normal", "mean": 0.0, "std": 1.0}})
    assert more.draw(range(20))["plant.m"] == a.draw(range(20))["plant.m"]
    # one seed per flight, shared by the controllers of a flight
    two = spec(vary, head={"controllers": ["adaptive", "pd"]})
    sc, ctrls, seeds, _ = two.flight_scenarios([0, 1, 2, 3])
    assert ctrls == ["adaptive", "pd", "adaptive", "pd"]
    assert seeds[0] == seeds[1] != seeds[2] == seeds[3]
    assert sc[0].plant.m == sc[1].plant.m


def test_values_reach_the_scenario() -> None:
    """Drawn and fixed values land where their paths say, through the loader."""
    s = spec(
        {"wind[1]": {"dist": "choice", "values": [0.25]},
         "plant.d_alpha[2]": {"dist": "choice", "values": [0.7]},
         "sensor.latency_s": {"dist": "choice", "values": [0.007]},
         "controller.adaptive.K_p[0]": {"dist": "choice", "values": [5.0]},
         "gusts[0].peak[0]": {"dist": "choice", "values": [1.5]}},
        set={"sensor.enabled": True, "model.m": 0.168, "plant.m": 0.2,
             "wind.gust": [{"peak": [0.0, 0.0, 0.0], "start_s": 1.0, "duration_s": 1.0}]},
    )  # fmt: skip
    sc = s.flight_scenarios([0])[0][0]
    assert sc.wind == (0.0, 0.25, 0.0)
    assert sc.plant.d_alpha[2] == 0.7 and sc.plant.d_alpha[0] == 0.3
    assert sc.plant.m == 0.2 and sc.model.m == 0.168
    assert sc.sensor.enabled and sc.sensor.latency_s == 0.007
    assert sc.controllers["adaptive"].K_p[0, 0] == 5.0
    assert sc.gusts[0].peak == (1.5, 0.0, 0.0)
    # the drawn scenario's TOML text is the scenario (it is what a recording embeds)
    from hil.scenario.loader import scenario_from_dict

    again = scenario_from_dict(tomllib.loads(sc.source_text))
    assert again.plant == sc.plant and again.wind == sc.wind and again.sensor == sc.sensor
    assert toml_path("impulses[1].start_s") == ["disturbance", "impulse", 1, "start_s"]
    assert toml_path("duration_s") == ["scenario", "duration_s"]


def test_the_mocap_feed_values_vary_per_flight() -> None:
    """sensor.jitter_s, dropout, network_latency_s and network_jitter_s are scenario values like
    the others: drawn per flight, through the loader (a drawn dropout >= 1 is its one-line
    error, named with the flight), flown by the batch kernel and counted in the table."""
    from hil.campaign.run import run_chunk

    feed = {
        "sensor.jitter_s": {"dist": "uniform", "low": 0.0, "high": 0.004},
        "sensor.dropout": {"dist": "uniform", "low": 0.05, "high": 0.3},
        "sensor.network_latency_s": {"dist": "choice", "values": [0.002]},
        "sensor.network_jitter_s": {"dist": "uniform", "low": 0.0, "high": 0.004},
    }
    s = spec(feed, set={"sensor.enabled": True, "winch.enabled": True}, head={"flights": 3})
    scenarios, _, seeds, values = s.flight_scenarios(range(3))
    for i, sc in enumerate(scenarios):
        assert sc.sensor.jitter_s == values["sensor.jitter_s"][i] > 0.0
        assert sc.sensor.dropout == values["sensor.dropout"][i] >= 0.05
        assert sc.sensor.network_latency_s == 0.002
        assert sc.sensor.network_jitter_s == values["sensor.network_jitter_s"][i]
    table = run_chunk(s, range(3))
    assert table["seed"].to_list() == seeds
    from hil.sim import simulate

    again = simulate(scenarios[1], seed=seeds[1])  # the table's flight is hil sim's
    assert table["n_frame_dropped"][1] == again.counts["frame_dropped"]
    assert table["status"][1] == again.status.value
    frames = 15 * 200 + 1
    for i, n in enumerate(table["n_frame_dropped"].to_list()):
        p = values["sensor.dropout"][i]
        assert abs(n - p * frames) < 5 * (frames * p * (1 - p)) ** 0.5, (i, n, p)
    too_lossy = spec(
        {"sensor.dropout": {"dist": "uniform", "low": 0.6, "high": 1.2}},
        set={"sensor.enabled": True},
    )
    with pytest.raises(
        CampaignError, match=r"flight \d+ \(sensor\.dropout = 1\.[0-9]+\).*dropout: must be a prob"
    ):
        too_lossy.flight_scenarios(range(20))


@pytest.mark.parametrize(
    ("vary", "message"),
    [
        ({"plant.mass": {"dist": "uniform", "low": 0, "high": 1}}, 'vary "plant.mass"'),
        ({"plant.d_alpha[7]": {"dist": "uniform", "low": 0, "high": 1}}, "plant.d_alpha[7]"),
        ({"nothing.here": {"dist": "uniform", "low": 0, "high": 1}}, "nothing.here"),
        ({"plant.m": {"dist": "uniform", "low": -0.2, "high": -0.1}}, "m: must be > 0"),
        ({"plant.m": {"dist": "gamma", "a": 1}}, "unknown distribution 'gamma'"),
        ({"plant.m": {"dist": "uniform", "low": 0.2}}, "high: missing"),
        ({"plant.m": {"dist": "uniform", "low": 0.3, "high": 0.2}}, "need low < high"),
        ({"plant.m": {"dist": "normal", "mean": 0.1, "std": 0}}, "std: must be > 0"),
        ({"sensor.latency_s": {"dist": "uniform", "low": 0, "high": 0.01}}, "sensor.enabled"),
    ],
)
def test_bad_specs_name_the_key(vary: dict[str, Any], message: str) -> None:
    with pytest.raises(CampaignError) as exc:
        spec(vary)
    text = str(exc.value)
    assert message in text and "\n" not in text


def test_a_drawn_value_out_of_range_names_flight_and_key() -> None:
    """The median is valid but the tail is not: the flight that draws it is named."""
    s = spec({"plant.m": {"dist": "normal", "mean": 0.05, "std": 0.1}})
    with pytest.raises(
        CampaignError, match=r"flight \d+ \(plant\.m = -[0-9.e-]+\).*m: must be > 0"
    ):
        s.flight_scenarios(range(50))


def test_toml_round_trip_of_every_bundled_scenario() -> None:
    for name in bundled_scenarios():
        raw = load_scenario(name).raw
        assert tomllib.loads(dumps_toml(raw)) == raw, name
