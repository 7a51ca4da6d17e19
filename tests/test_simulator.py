"""The simulator core: an independent per-hour oracle, invariants under any actions, determinism, batching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tclflex.core.errors import ActionsError
from tclflex.data import load_zone
from tclflex.sim import District, simulate, step
from tclflex.sim.evaluate import protocol_district


def oracle_district_net(district: District, actions: np.ndarray, start: int) -> np.ndarray:
    """SPEC.md's four steps of one hour, written out in plain Python floats."""
    n_hours, n_build = actions.shape[:2]
    soc = [[0.0, 0.0] for _ in range(n_build)]
    out = []
    for n in range(n_hours):
        t = start + n
        total = 0.0
        for b in range(n_build):
            electricity = 0.0
            for k in range(2):
                load = float(district.thermal_load_kwh[t, b, k])
                eff = float(district.efficiency[t, b, k])
                cap = float(district.capacity_kwh[b, k])
                headroom = float(district.nominal_power_kw[b, k]) * eff - load
                energy = min(max(float(actions[n, b, k]) * cap, -load), headroom)
                soc0 = soc[b][k] * (1 - float(district.loss_per_h[b, k]))
                new = soc0 + energy if energy >= 0 else max(0.0, soc0 + energy)
                new = min(new, cap)
                electricity += max(0.0, load + new - soc0) / eff
                soc[b][k] = new
            total += electricity + float(district.non_shiftable_kwh[t, b]) - float(district.pv_kwh[t, b])
        out.append(total)
    return np.array(out)


@pytest.fixture(scope="module")
def zone3() -> District:
    return protocol_district(load_zone(3), "full-year")[0]


def test_matches_oracle_on_random_actions_mid_year(zone3: District) -> None:
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1.5, 1.5, size=(72, zone3.n_buildings, 2))
    start = 4000  # a period that does not start at hour 0: every array indexed by the absolute hour
    ours = simulate(zone3, actions, start=start).district_net_kwh[0]
    np.testing.assert_allclose(ours, oracle_district_net(zone3, actions, start), rtol=0, atol=1e-9)


_actions = hnp.arrays(
    np.float64,
    st.tuples(st.integers(2, 30), st.just(9), st.just(2)),
    elements=st.floats(-3.0, 3.0, allow_nan=False),
)


@settings(max_examples=40, deadline=None)
@given(actions=_actions, start=st.integers(0, 8700))
def test_invariants_for_any_actions(zone1: District, actions: np.ndarray, start: int) -> None:
    tr = simulate(zone1, actions, start=start, record=True)
    assert tr.soc_kwh is not None and tr.device_electricity_kwh is not None and tr.building_net_kwh is not None
    soc = tr.soc_kwh[0]  # (N, B, 2)
    cap = zone1.capacity_kwh
    assert (soc >= 0).all()
    assert (soc <= cap).all()
    hours = np.arange(start, start + actions.shape[0])
    load = zone1.thermal_load_kwh[hours]
    eff = zone1.efficiency[hours]
    previous = np.concatenate([np.zeros((1, 9, 2)), soc[:-1]])
    balance = soc - previous * (1 - zone1.loss_per_h)  # energy into the tank this hour
    supply = tr.device_electricity_kwh[0] * eff  # thermal energy the device produced
    # the load is always met: supply = load + what went into the tank, never negative, within the device
    np.testing.assert_allclose(supply, load + balance, rtol=0, atol=1e-9)
    assert (supply >= -1e-12).all()
    assert (supply <= zone1.max_supply_kwh[hours] + 1e-9).all()
    # building and district net loads add up
    expected_net = tr.device_electricity_kwh[0].sum(-1) + zone1.non_shiftable_kwh[hours] - zone1.pv_kwh[hours]
    np.testing.assert_allclose(tr.building_net_kwh[0], expected_net, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.district_net_kwh[0], expected_net.sum(-1), rtol=0, atol=1e-9)
    # same inputs, same trajectory, bit for bit
    np.testing.assert_array_equal(simulate(zone1, actions, start=start).district_net_kwh, tr.district_net_kwh)


def test_scenarios_batch_equal_single_runs_and_split_periods(zone1: District) -> None:
    rng = np.random.default_rng(11)
    actions = rng.uniform(-0.5, 0.5, size=(5, 200, 9, 2))
    batch = simulate(zone1, actions, start=100)
    for s in range(5):
        single = simulate(zone1, actions[s], start=100)
        np.testing.assert_array_equal(batch.district_net_kwh[s], single.district_net_kwh[0])
        first = simulate(zone1, actions[s, :80], start=100)
        rest = simulate(zone1, actions[s, 80:], start=180, initial_soc_kwh=first.final_soc_kwh[0])
        np.testing.assert_array_equal(
            np.concatenate([first.district_net_kwh[0], rest.district_net_kwh[0]]), single.district_net_kwh[0]
        )


def test_step_equals_simulate(zone1: District) -> None:
    """Each field of an hour's step equals the recorded run; its clipping flags are that hour's alone (a run of one
    hour from the same state), for the tanks that exist, as booleans."""
    rng = np.random.default_rng(5)
    actions = rng.uniform(-0.4, 0.4, size=(2, 30, 9, 2))
    full = simulate(zone1, actions, start=10, record=True)
    assert simulate(zone1, actions, start=10).soc_kwh is None  # the traces only when asked for
    soc = np.zeros((2, 9, 2))
    flags = []
    for n in range(30):
        hour = simulate(zone1, actions[:, n : n + 1], start=10 + n, initial_soc_kwh=soc)
        result = step(zone1, soc, actions[:, n], 10 + n)
        soc = result.soc_kwh
        np.testing.assert_array_equal(result.district_net_kwh, full.district_net_kwh[:, n])
        np.testing.assert_array_equal(result.soc_kwh, full.soc_kwh[:, n])
        np.testing.assert_array_equal(result.device_electricity_kwh, full.device_electricity_kwh[:, n])
        np.testing.assert_array_equal(result.building_net_kwh, full.building_net_kwh[:, n])
        assert result.clipped.dtype == np.bool_
        np.testing.assert_array_equal(result.clipped, (hour.clipped_hours > 0) & zone1.has_tank)
        flags.append(result.clipped)
    np.testing.assert_array_equal(soc, full.final_soc_kwh)
    np.testing.assert_array_equal(np.sum(flags, axis=0), full.clipped_hours)
    assert 0.1 < np.mean(flags) < 0.9  # both kinds of hour occur


def test_results_are_frozen(zone1: District) -> None:
    """A run's trajectory, an hour's result and an hour's physics cannot be changed after the fact."""
    import dataclasses

    from tclflex.sim.core import HourPhysics

    result = step(zone1, np.zeros((1, 9, 2)), np.zeros((1, 9, 2)), 0)
    physics = HourPhysics(*(np.zeros((9, 2)),) * 5, np.zeros(9), np.zeros(9), zone1.has_tank)
    for obj, name in ((simulate(zone1, np.zeros((2, 9, 2))), "district_net_kwh"), (result, "soc_kwh"),
                      (physics, "pv_kwh")):  # fmt: skip
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, name, None)


def test_a_clip_of_a_fraction_of_a_kwh_is_counted_and_an_exact_fit_is_not(zone1: District) -> None:
    """By hand: a tank 0.5 kWh below full loses its hourly share before the action; asking for 0.2 kWh more than
    the room left is one clipped hour, asking for 0.2 kWh less is none, and the tank ends full or 0.2 short."""
    b, hour = 0, 4000
    cap, loss = zone1.capacity_kwh[b, 0], zone1.loss_per_h[b, 0]
    room = cap - (cap - 0.5) * (1 - loss)
    assert zone1.max_supply_kwh[hour, b, 0] - zone1.thermal_load_kwh[hour, b, 0] > room + 1  # only the tank clips
    soc = np.zeros((9, 2))
    soc[b, 0] = cap - 0.5
    for extra_kwh, clipped, end in ((0.2, 1, cap), (-0.2, 0, cap - 0.2)):
        actions = np.zeros((1, 9, 2))
        actions[0, b, 0] = (room + extra_kwh) / cap
        run = simulate(zone1, actions, start=hour, initial_soc_kwh=soc)
        assert run.clipped_hours[0, b, 0] == clipped and run.clipped_hours.sum() == clipped
        assert run.final_soc_kwh[0, b, 0] == pytest.approx(end, abs=1e-12)


def test_clipping_is_counted(zone1: District) -> None:
    # asking to discharge an empty tank is clipped in every hour for every existing tank
    tr = simulate(zone1, np.full((10, 9, 2), -0.5))
    assert (tr.clipped_hours[0][zone1.has_tank] == 10).all()
    # the RBC's charge of 0.091 x capacity at night fits the heat pump in winter: not all clipped
    assert (simulate(zone1, np.full((5, 9, 2), 0.05)).clipped_hours[0][zone1.has_tank] < 5).any()


def test_bad_inputs(zone1: District) -> None:
    for shape in ((10, 8, 2), (10, 10, 2), (10, 9, 3), (10, 9), (9, 2), (1, 1, 10, 9, 2)):
        with pytest.raises(ActionsError, match=r"^actions must have shape \(N, 9, 2\) or \(S, N, 9, 2\), got "):
            simulate(zone1, np.zeros(shape))
    last = zone1.n_hours - 5
    outside = rf"^hours {last}\.\.{last + 9} are outside the district's {zone1.n_hours} hours$"
    with pytest.raises(ActionsError, match=outside):
        simulate(zone1, np.zeros((10, 9, 2)), start=last)
    with pytest.raises(ActionsError, match=rf"^hours -1\.\.8 are outside the district's {zone1.n_hours} hours$"):
        simulate(zone1, np.zeros((10, 9, 2)), start=-1)
    # the last five hours are inside
    assert simulate(zone1, np.zeros((5, 9, 2)), start=zone1.n_hours - 5).district_net_kwh.shape == (1, 5)
    bad = np.zeros((10, 9, 2))
    bad[3, 2, 0] = np.nan
    with pytest.raises(ActionsError, match="NaN"):
        simulate(zone1, bad)
    with pytest.raises(ActionsError, match="state of charge"):
        simulate(zone1, np.zeros((3, 9, 2)), initial_soc_kwh=np.full((9, 2), -1.0))
