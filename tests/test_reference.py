"""The simulator against the 2020 release: reference costs, autosized devices and a full-year trajectory."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from conftest import REFERENCE_DIR
from tclflex.baselines import no_storage_actions, rbc_actions
from tclflex.core import cost
from tclflex.data import load_zone
from tclflex.sim import COOLING, DHW, District, simulate
from tclflex.sim.evaluate import evaluate_actions, policy_actions, protocol_district

# The figures the issue names (reference.json holds them to full precision).
NO_STORAGE_FULL_YEAR = {1: 99.99, 2: 104.43, 3: 105.43, 4: 104.29}
NO_STORAGE_TEST_SPLIT = {1: 99.52, 2: 105.80, 3: 104.82, 4: 103.19}


@pytest.mark.parametrize("protocol", ["full-year", "test-split"])
@pytest.mark.parametrize("zone", [1, 2, 3, 4])
def test_no_storage_relative_to_rbc(zone: int, protocol: str, reference: dict[str, Any]) -> None:
    district, hours = protocol_district(load_zone(zone), protocol)
    evaluation, _ = evaluate_actions(district, policy_actions(district, "none", hours), hours, protocol=protocol)
    expected = (NO_STORAGE_FULL_YEAR if protocol == "full-year" else NO_STORAGE_TEST_SPLIT)[zone]
    assert evaluation.score == pytest.approx(expected, abs=0.01)
    ref = reference["zones"] if protocol == "full-year" else reference["test_split"]["zones"]
    rel = ref[str(zone)]["no_storage_relative_to_rbc"]
    assert evaluation.score == pytest.approx(rel["total"], rel=1e-9)
    for metric in cost.SCORE_METRICS:
        assert evaluation.metrics[metric] == pytest.approx(rel[metric], rel=1e-9)
    assert evaluation.hours == (reference["period_hours"] if protocol == "full-year" else 4319)


@pytest.mark.parametrize("protocol", ["full-year", "test-split"])
@pytest.mark.parametrize("zone", [1, 2, 3, 4])
def test_rbc_raw_costs(zone: int, protocol: str, reference: dict[str, Any]) -> None:
    district, hours = protocol_district(load_zone(zone), protocol)
    trajectory = simulate(district, rbc_actions(district.data.hour[hours], district.n_buildings), start=hours.start)
    raw = cost.raw_costs(trajectory.district_net_kwh[0])
    ref = reference["zones"] if protocol == "full-year" else reference["test_split"]["zones"]
    expected = ref[str(zone)]["rbc_raw"]
    assert set(expected) <= set(raw)
    for metric, value in expected.items():
        assert float(raw[metric]) == pytest.approx(value, rel=1e-9), metric
    if protocol == "full-year":
        ns = simulate(district, no_storage_actions(hours.stop, district.n_buildings))
        for metric, value in ref[str(zone)]["no_storage_raw"].items():
            assert float(cost.raw_costs(ns.district_net_kwh[0])[metric]) == pytest.approx(value, rel=1e-9)


def _devices(district: District) -> dict[str, dict[str, Any]]:
    h = district.n_hours
    out = {}
    for b, attrs in enumerate(district.data.buildings):
        tanks = [k for k in (COOLING, DHW) if district.has_tank[b, k]]
        cop = district.efficiency[:, b, COOLING]
        out[attrs.name] = {
            "pv_kW": attrs.pv_installed_kw,
            "hp_nominal_kW": district.nominal_power_kw[b, COOLING],
            "ewh_nominal_kW": district.nominal_power_kw[b, DHW],
            "cool_storage_kWh": district.capacity_kwh[b, COOLING],
            "dhw_storage_kWh": district.capacity_kwh[b, DHW],
            "annual_cool_kWh": district.thermal_load_kwh[:h, b, COOLING].sum(),
            "annual_dhw_kWh": district.thermal_load_kwh[:h, b, DHW].sum(),
            "annual_nonshift_kWh": district.non_shiftable_kwh[:, b].sum(),
            "annual_pv_kWh": district.pv_kwh[:, b].sum(),
            "cop_min": cop.min(),
            "cop_mean": cop.mean(),
            "action_low": [-float(district.action_bound[b, k]) for k in tanks],
            "action_high": [float(district.action_bound[b, k]) for k in tanks],
        }
    return out


@pytest.mark.parametrize("zone", [1, 2, 3, 4])
def test_autosized_devices(zone: int, reference: dict[str, Any]) -> None:
    district, _ = protocol_district(load_zone(zone), "full-year")
    ours = _devices(district)
    expected = reference["zones"][str(zone)]["devices"]
    assert list(ours) == list(expected)
    for building, values in expected.items():
        for key, value in values.items():
            if isinstance(value, list):
                assert ours[building][key] == pytest.approx(value, rel=1e-7), (building, key)
            else:
                assert ours[building][key] == pytest.approx(value, rel=1e-9, abs=1e-12), (building, key)


def test_conformance_trajectory_zone1(zone1: District) -> None:
    ref = np.load(REFERENCE_DIR / "conformance_zone1_sine.npz")
    np.testing.assert_array_equal(zone1.n_tanks, ref["nact"])
    trajectory = simulate(zone1, ref["actions"])
    np.testing.assert_allclose(trajectory.district_net_kwh[0], ref["district_net"], rtol=0, atol=1e-6)
