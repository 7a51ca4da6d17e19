"""The TCL population's battery, its identification, the priority-stack dispatch, the tracking task and
``tclflex tcl track``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tclflex.app.cli import main
from tclflex.tcl import fleets, signals
from tclflex.tcl.battery import battery_from_parameters, state_of_charge_kwh
from tclflex.tcl.devices import FirstOrderTcls
from tclflex.tcl.dispatch import Predictor, priority_stack
from tclflex.tcl.population import PopulationState, initial_state, simulate
from tclflex.tcl.track import TrackConfig, identification_day, run_tracking


def _at_setpoints(devices: FirstOrderTcls) -> PopulationState:
    n = devices.n_devices
    return PopulationState(devices.thermostats.setpoint_c[None].copy(), np.zeros((1, n), bool), np.full((1, n), 1e9))


@pytest.mark.parametrize("direction", [1, -1])
def test_the_batterys_energy_matches_the_population_pushed_to_its_limit(direction: int) -> None:
    # from every setpoint, every device forced on (off): the energy above (below) the baseline until the
    # thermostats end it is the battery's C_b, plus what dissipates meanwhile (dx/dt = -a x + P - P0)
    rng = np.random.default_rng(0)
    acs = fleets.air_conditioners(300, rng, lockout_s=0.0)
    ambient, dt = 30.0, 4.0
    n = 3 * 900  # three hours: every device reaches its band's edge
    battery = battery_from_parameters(acs, np.full(n, ambient))
    state = _at_setpoints(acs)
    commands = np.full((1, n, 300), direction, dtype=np.int8)
    out = simulate(acs, state, np.full(n, ambient), dt, commands=commands, record_every=1)
    assert out.temperature_c is not None
    assert out.power_kw[0, 0] == pytest.approx(
        battery.baseline_kw[0] + (battery.upper_kw[0] if direction > 0 else battery.lower_kw[0])
    )  # all on: P0 + n+; all off: P0 - n- = 0
    shifted = direction * (out.power_kw[0] - battery.baseline_kw).sum() * dt / 3600
    x = state_of_charge_kwh(acs, out.temperature_c[0])
    r, c = acs.resistance_c_per_kw, acs.capacitance_kwh_per_c
    dissipated = (
        direction
        * (
            (acs.capacitance_kwh_per_c / acs.cop * (acs.thermostats.setpoint_c - out.temperature_c[0]) / (r * c)).sum(1)
        ).sum()
        * dt
        / 3600
    )
    assert direction * x[-1] == pytest.approx(battery.capacity_kwh, rel=5e-3)  # every device at its edge (a step)
    assert shifted == pytest.approx(battery.capacity_kwh + dissipated, rel=5e-3)
    assert dissipated > 0


def test_the_identified_battery_comes_near_the_true_one() -> None:
    rng = np.random.default_rng(2)
    acs = fleets.air_conditioners(1000, rng)
    hourly = 28.0 + 4.0 * np.sin(np.arange(25) / 24 * 2 * np.pi)
    state = initial_state(acs, 1, hourly[0], rng)
    simulate(acs, state, np.full(900, hourly[0]), 4.0)
    fit = identification_day(acs, state, hourly, 4.0, rng)["identified"]
    true = battery_from_parameters(acs, np.array([24.0, 28.0, 32.0]))
    assert fit.capacity_kwh == pytest.approx(true.capacity_kwh, rel=0.1)
    np.testing.assert_allclose(fit.battery(np.array([24.0, 28.0, 32.0])).baseline_kw, true.baseline_kw, rtol=0.05)
    assert fit.rated_kw == pytest.approx(acs.electric_power_kw.sum(), rel=0.05)


def test_the_lagged_charge_is_the_exact_solution_for_a_linear_input() -> None:
    """dz_m/dt = (z - z_m) / tau with z linear over each step: z rising from 0 to 1 over the first step reaches
    g = 1 - tau (1 - exp(-dt / tau)) / dt, then relaxes to 1 as 1 - (1 - g) exp(-(t - dt) / tau); a ramp z = t gives
    t - tau (1 - exp(-t / tau)) at every sample."""
    from tclflex.tcl.battery import _lagged

    tau, dt = 0.4, 0.05
    t = np.arange(41) * dt
    step = np.r_[0.0, np.ones(40)]  # 0 at the first sample, 1 from the second on: linear over the first step
    flat = _lagged(step, dt / tau)[1:]
    exact = 1 - (1 - np.exp(-dt / tau)) * tau / dt * np.exp(-(t[1:] - dt) / tau)  # after the ramp's gain g
    np.testing.assert_allclose(flat, exact, rtol=1e-12)
    np.testing.assert_allclose(_lagged(t, dt / tau), t - tau * (1 - np.exp(-t / tau)), rtol=1e-12, atol=1e-15)


def test_identify_recovers_a_battery_with_a_mass_and_one_without() -> None:
    """Power made by a two-charge battery whose mass lags the air by one of the tried lags, plus a meter's noise
    of 0.5 kW: the fit finds that lag (or a neighbour), the baseline's terms and the baseline at the data's mean
    charge; C_a + C_m to within 5 % only, since the mass's charging term is nearly a multiple of the two charges'
    difference (the lag's own equation). The same power without the mass's terms is fitted without a mass."""
    from tclflex.tcl.battery import MASS_LAGS_H, _lagged, identify

    rng = np.random.default_rng(0)
    n, dt_h, tau = 1440, 1 / 60, MASS_LAGS_H[17]
    z = np.clip(np.cumsum(rng.normal(0, 0.02, n + 1)) - 0.3, -0.9, 0.9)
    amb = 28 + 3 * np.sin(np.arange(n) / n * 2 * np.pi)
    zm = _lagged(z, dt_h / tau)
    c_a, c_m, a_a, a_m = 80.0, 300.0, 2.0, 0.1
    mid, mid_m = (z[1:] + z[:-1]) / 2, (zm[1:] + zm[:-1]) / 2
    base = -1800 + 85 * amb + c_a * np.diff(z) / dt_h + a_a * c_a * mid
    power = base + c_m * np.diff(zm) / dt_h + a_m * c_m * mid_m
    noise = rng.normal(0, 0.5, n)
    count = power / 4.0
    fit = identify(power + noise, amb, count, 1000, z, 60.0)
    assert MASS_LAGS_H[16] <= fit.mass_lag_h <= MASS_LAGS_H[18] and fit.rms_error_kw < 0.55
    assert (fit.beta0_kw, fit.beta1_kw_per_c) == (pytest.approx(-1800, rel=0.01), pytest.approx(85, rel=0.01))
    assert fit.capacity_kwh == pytest.approx(c_a + c_m, rel=0.05)
    assert fit.mean_charge == pytest.approx(mid.mean()) and fit.rated_kw == pytest.approx(4000.0, rel=1e-3)
    held = a_a * c_a * mid.mean() + a_m * c_m * mid_m.mean()
    battery = fit.battery(np.array([27.0, 30.0]))
    np.testing.assert_allclose(battery.baseline_kw, -1800 + 85 * np.array([27.0, 30.0]) + held, rtol=0.01)
    assert battery.capacity_kwh == pytest.approx(fit.capacity_kwh * (1 - abs(mid.mean())), rel=1e-12)
    air_only = identify(base + noise, amb, count, 1000, z, 60.0)
    assert air_only.mass_lag_h == 0.0 and air_only.capacity_kwh == pytest.approx(c_a, rel=0.01)
    assert air_only.dissipation_per_h == pytest.approx(a_a, rel=0.05)
    assert air_only.mean_charge_kw == pytest.approx(a_a * c_a * mid.mean(), rel=0.05)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), model=st.sampled_from(["first", "second"]), swing=st.floats(0.0, 0.6))
def test_the_dispatch_never_breaks_a_lockout_or_a_band_and_predicts_its_power(seed: int, model: str,
                                                                              swing: float) -> None:  # fmt: skip
    rng = np.random.default_rng(seed)
    devices = fleets.air_conditioners(150, rng) if model == "first" else fleets.houses(150, rng)
    ambient, dt = 31.0, 4.0
    state = initial_state(devices, 1, ambient, rng)
    simulate(devices, state, np.full(450, ambient), dt)
    predictor = Predictor(devices, dt)
    commands = np.zeros((1, 1, 150), dtype=np.int8)
    mean = battery_from_parameters(devices, np.array([ambient])).baseline_kw[0]
    lockout = devices.thermostats.lockout_s
    last = np.where(state.since_switch_s[0] < lockout, -state.since_switch_s[0], -np.inf)
    commanded = np.full(150, -np.inf)
    for k in range(300):
        request = mean * (1 + swing * rng.uniform(-1, 1))
        expected = priority_stack(request, devices, state, predictor(state, ambient), commands[0, 0])
        before = state.on[0].copy()
        out = simulate(devices, state, np.array([ambient]), dt, commands=commands)
        assert out.power_kw[0, 0] == pytest.approx(expected, abs=1e-6)  # the thermostats' switches foreseen
        switched = state.on[0] != before
        assert (k * dt - last[switched] >= devices.thermostats.lockout_s[switched]).all()
        last[switched] = k * dt
        assert out.refused_commands.sum() == 0
        commanded[commands[0, 0] != 0] = k * dt
        # a device commanded within its lockout (and the step after) stays in its band; others may leave it
        # only as their thermostat's own lockout lets them (a house's air crosses its band in minutes)
        outside = out.outside_band_c_h[0] > 0
        assert (k * dt - commanded[outside] > lockout[outside] + dt).all()


def test_the_signal_is_bounded_fast_and_near_energy_neutral() -> None:
    r = signals.regd_like(2.0, np.random.default_rng(0))
    assert r.shape == (3600,)
    assert r.min() >= -1 and r.max() <= 1 and (np.abs(r) == 1).mean() <= 0.011
    assert signals.max_energy_h(r, 2.0) < 0.05  # its running integral stays within 3 minutes at full power
    np.testing.assert_array_equal(r, signals.regd_like(2.0, np.random.default_rng(0)))
    np.testing.assert_allclose(signals.at_steps(np.array([1.0, 3.0, -1.0, 1.0]), 4.0, 2), [2.0, 0.0])
    np.testing.assert_allclose(signals.at_steps(np.array([1.0, 3.0]), 1.0, 4), [1.0, 1.0, 3.0, 3.0])


def test_the_priority_stack_tracks_where_the_baselines_do_not() -> None:
    results = {c: run_tracking(TrackConfig(n_devices=1000, hours=1.0, controller=c, seed=3))
               for c in ("priority", "setpoint", "uncontrolled")}  # fmt: skip
    priority = results["priority"]
    assert priority["tracking_rms_pct"] < 3.0
    assert priority["comfort_violation_degree_hours"] == 0.0 and priority["lockout_violations"] == 0
    assert results["uncontrolled"]["tracking_rms_pct"] > 10 * priority["tracking_rms_pct"]
    assert results["setpoint"]["tracking_rms_pct"] > 3 * priority["tracking_rms_pct"]
    assert results["uncontrolled"]["energy_vs_uncontrolled_pct"] == 0.0
    # the same seed: the same devices, identification, signal and offer for every controller
    assert len({r["offered_kw"] for r in results.values()}) == 1


def test_tcl_track_from_the_command_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "track"
    assert main(["tcl", "track", "--n", "200", "--hours", "0.5", "--seed", "1", "--json", "--out", str(out)]) == 0
    metrics = json.loads(capsys.readouterr().out)
    for key in ("tracking_rms_pct", "comfort_violation_degree_hours", "lockout_violations",
                "switches_per_device_hour", "device_steps_per_s"):  # fmt: skip
        assert key in metrics
    record = json.loads((out / "result.json").read_text())
    assert record["tracking_rms_pct"] == metrics["tracking_rms_pct"]
    assert record["config"]["n_devices"] == 200 and "commit" in record["provenance"]
    lines = (out / "series.csv").read_text().splitlines()
    assert lines[0].startswith("step,time_s,request_kw,power_kw") and len(lines) == 1 + 450
    assert (out / "tracking.png").stat().st_size > 10_000


@pytest.mark.parametrize(("argv", "message"), [
    (["--n", "0"], "--n must be at least 1"),
    (["--hours", "30"], "--hours must be in"),
    (["--dt", "3"], "--dt must be one of"),
    (["--offer", "0"], "--offer must be in"),
    (["--hours", "0.005", "--dt", "60"], "whole number of at least two 60 s steps"),
])  # fmt: skip
def test_tcl_track_refuses_bad_input_in_one_line(argv: list[str], message: str, capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "never"
    assert main(["tcl", "track", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("action", ["setpoint", "power"])
def test_the_population_environment(action: str) -> None:
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import tclflex  # noqa: F401  (registers the ids)

    env = gymnasium.make("tclflex/TclPopulation-v0", n_devices=1000, hours=0.25, action=action)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (24,) and obs.dtype == np.float32
    assert obs[4:].sum() == pytest.approx(1.0)  # every device in one slot
    total, steps = 0.0, 0
    done = False
    while not done:
        # following the signal itself: for the power action, the request is the target
        obs, reward, terminated, truncated, _ = env.step(np.array([obs[0]], dtype=np.float32))
        total += float(reward)
        steps += 1
        done = terminated or truncated
    assert steps == 225
    if action == "power":
        assert total / steps > -0.003  # the priority stack follows what it is asked for (RMS < 5.5 % of F)
    again = gymnasium.make("tclflex/TclPopulation-v0", n_devices=1000, hours=0.25, action=action)
    np.testing.assert_array_equal(again.reset(seed=1)[0], env.reset(seed=1)[0])


def test_the_papers_aggregator_and_the_mpc_run_on_populations() -> None:
    from tclflex.tcl.district import run_population_district

    runs = {a: run_population_district(1, slice(4800, 4824), a, devices_per_building=20, seed=2)
            for a in ("none", "filter", "mpc")}  # fmt: skip
    # holding the baselines smooths the thermostats' own swings (20 devices a kind a building: ramping 0.76) and
    # changes little else; both aggregators flatten the load much further
    none = runs["none"]
    assert 90 < none["score"] <= 100 and none["metrics"]["net_electricity_consumption"] == pytest.approx(1, abs=0.01)
    for name in ("filter", "mpc"):
        assert runs[name]["score"] < none["score"] - 15
        assert runs[name]["metrics"]["ramping"] < 0.5 * none["metrics"]["ramping"]
        assert runs[name]["comfort_violation_degree_hours"] == 0.0
    # the same devices, the same reference: the thermostats alone do not depend on the aggregator
    np.testing.assert_array_equal(runs["filter"]["reference_net_kwh"], runs["mpc"]["reference_net_kwh"])
    assert runs["filter"]["devices"] == runs["none"]["devices"] > 9 * 20


def test_tcl_district_from_the_command_line(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "district"
    argv = ["tcl", "district", "--hours", "4800:4806", "--devices", "5", "--aggregator", "none", "--json"]
    assert main([*argv, "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["hours"] == [4800, 4806] and result["devices"] > 0
    assert json.loads((out / "result.json").read_text())["score"] == result["score"]
    assert len((out / "net.csv").read_text().splitlines()) == 1 + 6
    assert main(["tcl", "district", "--hours", "4800:4801", "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err.strip()
    assert "at least 2 are needed" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "never").exists()


def test_a_district_run_to_the_data_s_last_hour_and_bad_steps() -> None:
    from tclflex.core.errors import ConfigError
    from tclflex.tcl.district import run_population_district

    # the aggregators' windows reach past the data's end: the forecasts hold its last hour, as the loop's own do
    for name in ("filter", "mpc"):
        run = run_population_district(1, slice(8750, 8760), name, devices_per_building=3)
        assert np.isfinite(run["score"]) and run["district_net_kwh"].shape == (10,)
    with pytest.raises(ConfigError, match="dt_s must be between"):
        run_population_district(1, slice(4800, 4802), "none", devices_per_building=3, dt_s=0.0)
