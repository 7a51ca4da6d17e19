"""No forecaster or aggregator of the closed loop reads the future: the loop run on a district and on the same
district with every series changed after hour t (weather and its forecasts, loads, PV; the devices sized as
before) applies the same actions and meters the same district load at every hour up to t, and different ones after.

The district: zone 1's first three buildings, 1 July to 9 August; t falls in August, so the training months the
aggregators and forecasters take their statistics from (July, an odd month) are the same in both. The oracle
forecaster and the oracle aggregator read the future by design and are not here."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from helpers import changed_after, tiny_folder
from tclflex.core.cache import clear_cache
from tclflex.data import load_folder
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.forecast.registry import make_forecaster
from tclflex.scheme import run_scheme, training_net_demand
from tclflex.scheme.config import load_config
from tclflex.sim import District, build_district

T = 24 * 31 + 30  # 2 August, 06:00 (the district starts on 1 July)
HOURS = slice(T - 60, T + 40)


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """One forecast cache for the module: each district's learned forecasts are computed once."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("TCLFLEX_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def districts(tmp_path_factory: pytest.TempPathFactory) -> tuple[District, District]:
    data = load_folder(tiny_folder(tmp_path_factory.mktemp("leak") / "district", 1, 3, 40, 181))
    original = build_district(data)
    changed_data = changed_after(data, T, np.random.default_rng(5))
    rebuilt = build_district(changed_data)
    sizing = ("nominal_power_kw", "capacity_kwh", "has_tank", "action_bound")
    changed = dataclasses.replace(
        rebuilt,
        **{name: getattr(original, name) for name in sizing},
        max_supply_kwh=original.nominal_power_kw[None] * rebuilt.efficiency,
    )
    assert not np.array_equal(changed.thermal_load_kwh[T + 1 :], original.thermal_load_kwh[T + 1 :])
    return original, changed


@pytest.fixture(scope="module")
def learned_forecasts(districts: tuple[District, District]) -> None:
    """The learned forecasts of both districts, made back to back and cached for the runs, after a first inference
    that is thrown away. On the CI machine a district's learned forecasts made before a closed loop had run in the
    process once differed (by about 1e-6) from those made after, which the loop read as a difference between the
    districts (one district's were made in one test, the other's in the next); not reproduced on the development
    machine, cause not found. Only the learned cases ask for it: the others stay free of torch (mutmut's forked
    workers hang in torch once their parent has used it)."""
    original, changed = districts
    forecasters = sorted({f for _, f in CASES if f.startswith("seq2seq")})
    for forecaster in forecasters:
        make_forecaster(forecaster, original.data, original.data)
    clear_cache()
    for forecaster in forecasters:
        for district in (original, changed):
            make_forecaster(forecaster, district.data, district.data)


def _run(district: District, config_name: str, forecaster: str) -> tuple[np.ndarray, np.ndarray]:
    config = load_config(config_name).replace(forecaster=forecaster)
    training = training_net_demand(no_storage_net_kwh(district.data), district.data.month)
    run = run_scheme(district, HOURS, config, 3, training, training_data=district.data)
    return run.actions, run.district_net_kwh


CASES = [
    ("paper", "persistence"),
    ("paper", "yesterday"),
    ("paper", "seq2seq"),
    ("paper", "seq2seq+yesterday"),
    ("paper", "seq2seq-mape+gbm+weekly"),
    ("flexibility", "seq2seq+weekly"),
    ("flexibility_hourly_gain", "persistence"),
    ("mpc_weekly", "seq2seq+weekly"),
    ("mpc_weekly", "seq2seq+district+schedule+cooling+weekly"),
    ("mpc", "seq2seq+yesterday"),
]


@pytest.mark.parametrize(("config_name", "forecaster"), CASES)
def test_nothing_after_t_changes_the_loop_up_to_t(
    districts: tuple[District, District], config_name: str, forecaster: str, request: pytest.FixtureRequest
) -> None:
    if forecaster.startswith("seq2seq"):
        request.getfixturevalue("learned_forecasts")
    original, changed = districts
    actions_a, net_a = _run(original, config_name, forecaster)
    actions_b, net_b = _run(changed, config_name, forecaster)
    upto = T - HOURS.start + 1  # the run's hours up to and including t
    np.testing.assert_array_equal(actions_a[:upto], actions_b[:upto])
    np.testing.assert_array_equal(net_a[:upto], net_b[:upto])
    assert not np.array_equal(net_a[upto:], net_b[upto:])


@pytest.mark.parametrize(
    "switches",
    [{}, {"es_hindsight_confirm_days": 1}, {"es_hindsight_stored_worth": True}, {"es_hindsight_return": "score"}],
    ids=["plain", "confirmed", "stored-worth", "score"],
)
def test_the_hindsight_replay_reads_nothing_after_its_day(
    districts: tuple[District, District], switches: dict[str, object]
) -> None:
    """The hindsight ES replays each day once it has ended: with every series changed after hour T, the last hour
    of a run day, the policy after that day (and its replay) is the same; the next day's replay sees the change.
    With a confirmation, the candidate proposed after the first day is judged on the second's replay."""
    hours = slice(T - 47, T + 25)  # run days [T-47, T-24], [T-23, T], [T+1, T+24]
    config = load_config("paper").replace(forecaster="persistence", es_hindsight=True, **switches)
    policies = []
    for district in districts:
        training = training_net_demand(no_storage_net_kwh(district.data), district.data.month)
        run = run_scheme(district, hours, config, 3, training, training_data=district.data)
        assert run.policy_by_day is not None and run.policy_by_day.shape[0] == 3
        policies.append(run.policy_by_day)
    np.testing.assert_array_equal(policies[0][:2], policies[1][:2])
    if "es_hindsight_confirm_days" in switches:  # the second day's replays judge the first day's step
        return
    assert not np.array_equal(policies[0][2], policies[1][2])
    assert not np.array_equal(policies[0][1], policies[0][0])  # it learns every day
