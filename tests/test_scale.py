"""Scale: synthetic districts, the sharded building layer, the local / processes / Ray backends."""

from __future__ import annotations

import json
import os
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tclflex.aggregator.policy import ClassPolicyLayout
from tclflex.app.cli import main
from tclflex.core.errors import BackendError, ConfigError, DataError
from tclflex.data import DistrictData, load_folder
from tclflex.forecast.base import no_storage_net_kwh
from tclflex.scale import synth
from tclflex.scale.backends import make_backend
from tclflex.scale.run import es_generation, run_district, training_day_starts
from tclflex.scale.shard import SUM_BITS, ScaleConfig, fixed_sum, from_fixed
from tclflex.scheme import run_scheme, training_net_demand
from tclflex.scheme.config import BuildingsConfig, RunConfig
from tclflex.sim import build_district

IDENTITY = synth.SynthOptions(
    max_shift_h=0, size_range=(1, 1), series_jitter=0, daily_noise=0, tank_ratio_range=(1, 1), pv_range=(1, 1)
)
DAY = slice(4344, 4368)
MASK64 = (1 << 64) - 1


@pytest.fixture(scope="module")
def small() -> synth.SyntheticDistrict:
    return synth.generate(40, 7)


def _splitmix_unit(seed: int, building: int, day: int, series: int) -> float:
    """An independent, pure-Python splitmix64 of the generator's counter hash."""
    x = (seed * 0x9E3779B97F4A7C15) & MASK64
    x ^= (building * 0xBF58476D1CE4E5B9) & MASK64
    x ^= (day * 0x94D049BB133111EB) & MASK64
    x ^= ((series + 1) * 0xD6E8FEB86659FD93) & MASK64
    x ^= x >> 30
    x = (x * 0xBF58476D1CE4E5B9) & MASK64
    x ^= x >> 27
    x = (x * 0x94D049BB133111EB) & MASK64
    x ^= x >> 31
    return (x >> 11) * 2.0 / 2**53 - 1.0


def test_synthetic_district_is_reproducible_and_follows_its_formula(small: synth.SyntheticDistrict) -> None:
    again = synth.generate(40, 7)
    for name in ("base_index", "shift_h", "load_scale", "attributes", "nominal_power_kw", "capacity_kwh"):
        np.testing.assert_array_equal(getattr(small, name), getattr(again, name))
    other = synth.generate(40, 8)
    assert not np.array_equal(small.load_scale, other.load_scale)
    hours = np.array([0, 5000, 8759])
    loads, solar, t_out = small.expand(hours)
    assert loads.dtype == np.float32 and solar.dtype == np.float32
    base = small.base
    for n in (0, 17, 39):
        b = int(small.base_index[n])
        for m, t in enumerate(hours):
            src = (t + int(small.shift_h[n])) % base.n_hours
            for k in range(3):
                u = _splitmix_unit(7, n, int(t) // 24, k)
                expected = small.load_scale[n, k] * (1 + small.daily_noise[n] * u) * float(base.loads[k, b, src])
                assert loads[m, n, k] == np.float32(expected)
            z = int(base.base_zone[b])
            assert solar[m, n] == base.solar_per_kw[z, t] and t_out[m, n] == base.outdoor_temperature_c[z, t]
    # a shard computes its buildings' hours exactly as the whole district does
    part = small.subset(np.arange(10, 20))
    np.testing.assert_array_equal(part.expand(hours)[0], loads[:, 10:20])


def test_saved_district_round_trips_and_bad_folders_are_named(tmp_path: Path, small: synth.SyntheticDistrict) -> None:
    synth.save(small, tmp_path / "d")
    back = synth.load(tmp_path / "d")
    np.testing.assert_array_equal(back.expand(np.arange(30))[0], small.expand(np.arange(30))[0])
    np.testing.assert_array_equal(back.share_weight, small.share_weight)
    with pytest.raises(DataError, match=r"district\.json: file not found"):
        synth.load(tmp_path / "missing")
    (tmp_path / "d" / synth.SPEC_FILE).write_bytes(b"not an npz")
    with pytest.raises(DataError, match="not a readable synthetic district"):
        synth.load(tmp_path / "d")
    with pytest.raises(ConfigError):
        synth.generate(0, 1)
    with pytest.raises(ConfigError):
        synth.generate(5, 1, zones=(5,))


def test_exported_csv_builds_the_same_physics(tmp_path: Path) -> None:
    """The --data DIR export, loaded and built by the simulator's own code, is the synthetic physics exactly:
    the hourly arrays and the autosizing."""
    district = synth.generate(12, 3, zones=(2, 3))
    folders = synth.export_csv(district, tmp_path)
    assert sorted(f.name for f in folders) == ["zone_2", "zone_3"]
    zone_of = district.base.base_zone[district.base_index]
    hours = np.arange(district.n_hours)
    for folder in folders:
        zi = district.base.zones.index(int(folder.name.split("_")[1]))
        part = district.subset(np.flatnonzero(zone_of == zi))
        built = build_district(load_folder(folder))
        physics = part.physics(hours)
        for name in ("thermal_load_kwh", "efficiency", "max_supply_kwh", "non_shiftable_kwh", "pv_kwh"):
            np.testing.assert_array_equal(getattr(built, name), getattr(physics, name), err_msg=name)
        np.testing.assert_array_equal(built.nominal_power_kw, part.nominal_power_kw)
        np.testing.assert_array_equal(built.capacity_kwh, part.capacity_kwh)
        np.testing.assert_array_equal(built.has_tank, part.has_tank)
        np.testing.assert_allclose(no_storage_net_kwh(built.data), physics.idle_net_kwh, rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="small districts"):
        synth.export_csv(district, tmp_path, max_buildings=5)


def test_fixed_point_sums_are_exact_and_order_free() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(-100, 100, size=1000)
    parts = np.array_split(rng.permutation(x), 7)
    total = sum(int(fixed_sum(p)) for p in parts)
    assert total == int(fixed_sum(x))
    exact = sum(round(v * 2**SUM_BITS) for v in x)  # Python integers: no overflow, no rounding
    assert total == exact
    assert abs(from_fixed(np.array(total)) - x.sum()) < 1000 * 2.0**-SUM_BITS
    with pytest.raises(ConfigError):
        fixed_sum(np.array([np.nan]))


def _zone1_copies(folder: Path) -> tuple[synth.SyntheticDistrict, DistrictData]:
    """Nine untransformed synthetic copies of zone 1's buildings, each its own class, and their data exported to
    ``folder`` and read back (what ``run_scheme`` runs on)."""
    district = synth.generate(9, 0, zones=(1,), options=IDENTITY)
    district = synth.size_devices(replace(district, base_index=np.arange(9), attributes=district.base.attributes))
    (exported,) = synth.export_csv(district, folder)
    return district, load_folder(exported)


@pytest.mark.parametrize(("apportion", "learn"), [("fixed", False), ("flexibility", False), ("fixed", True)])
def test_sharded_scheme_equals_the_single_district_scheme(tmp_path: Path, apportion: str, learn: bool) -> None:
    """Nine synthetic copies of zone 1 (no transformation), run by the sharded coordinator, follow the same
    trajectory as the closed loop of run_scheme on the exported data (oracle, no ES, parameters known or
    learned from the truth by prediction error)."""
    district, data = _zone1_copies(tmp_path)
    hours = slice(4344, 4392)
    config = RunConfig(
        forecaster="oracle", es_enabled=False, apportion=apportion,
        buildings=BuildingsConfig(learn_parameters=learn, parameter_spread=0.2 if learn else 0.0),
    )  # fmt: skip
    ref = run_scheme(build_district(data), hours, config, 0, training_net_demand(no_storage_net_kwh(data), data.month))
    scale_config = ScaleConfig(apportion=apportion, learn_parameters=learn, parameter_spread=0.2 if learn else 0.0)
    initial = None
    if learn:  # run_scheme's initial kappa: the truth perturbed from the seed's first stream
        from tclflex.control.parameters import ModelParameters
        from tclflex.scale.shard import true_parameters

        rng = np.random.default_rng(np.random.SeedSequence(0).spawn(2)[0])
        initial = ModelParameters.perturbed(true_parameters(district).values, rng, 0.2).values
    backend = make_backend("local", district, 3, scale_config)
    try:
        run = run_district(backend, scale_config, hours, 9, initial_kappa=initial)
    finally:
        backend.close()
    # the only difference: the aggregates are sums of multiples of 2^-24 kWh
    np.testing.assert_allclose(run.district_net_kwh[0], ref.district_net_kwh, rtol=1e-7, atol=1e-5)
    assert abs(run.scores[0] - ref.evaluation.score) < 1e-5
    assert run.qp_not_optimal == 0
    if learn:  # the learning moved the trajectory: the same start without it differs after the first update
        backend = make_backend("local", district, 1, ScaleConfig())
        try:
            fixed = run_district(backend, ScaleConfig(), hours, 9, initial_kappa=initial).district_net_kwh[0]
        finally:
            backend.close()
        np.testing.assert_array_equal(fixed[:24], run.district_net_kwh[0, :24])
        assert np.abs(fixed[24:] - run.district_net_kwh[0, 24:]).max() > 1e-3


def _run(
    backend_name: str, district: synth.SyntheticDistrict, shards: int, thetas: np.ndarray, config: ScaleConfig
) -> np.ndarray:
    backend = make_backend(backend_name, district, shards, config, ray_num_cpus=2)
    try:
        return run_district(backend, config, DAY, len(district.base.names), thetas=thetas).district_net_kwh
    finally:
        backend.close()


def test_every_backend_gives_the_single_process_result(small: synth.SyntheticDistrict) -> None:
    """A day of a small district, two scenarios with different policies, flexibility apportioning: local with
    one shard, local with three, two worker processes and two Ray actors (Ray started here with 2 CPUs) give
    bit-identical district loads."""
    config = ScaleConfig(apportion="flexibility")
    layout = ClassPolicyLayout(12, small.base_index, small.share_weight, len(small.base.names))
    rng = np.random.default_rng(1)
    thetas = layout.initial_theta()[None] + 0.05 * rng.standard_normal((2, layout.size))
    reference = _run("local", small, 1, thetas, config)
    assert not np.array_equal(reference[0], reference[1])
    for name, shards in (("local", 3), ("processes", 2), ("ray", 2)):
        got = _run(name, small, shards, thetas, config)
        assert np.abs(got - reference).max() <= 1e-9, name
        np.testing.assert_array_equal(got, reference, err_msg=name)


def test_messages_do_not_grow_with_the_shard(small: synth.SyntheticDistrict) -> None:
    config = ScaleConfig(apportion="flexibility")
    sizes = []
    for n in (5, 40):
        backend = make_backend("local", small.subset(np.arange(n)), 1, config)
        try:
            run = run_district(backend, config, slice(100, 102), 36)
        finally:
            backend.close()
        sizes.append(run.message_bytes)
    assert sizes[0] == sizes[1]


@pytest.mark.parametrize("backend_name", ["processes", "ray"])
def test_a_killed_worker_fails_the_run_with_a_clear_message(small: synth.SyntheticDistrict, backend_name: str) -> None:
    config = ScaleConfig()
    backend = make_backend(backend_name, small, 2, config, ray_num_cpus=2)
    pid = backend.worker_pids()[1]
    assert pid != os.getpid()

    def kill_at_hour_5(i: int) -> None:
        if i == 5:
            os.kill(pid, signal.SIGKILL)

    try:
        with pytest.raises(BackendError, match=r"shard (worker|actor) 1 .*died"):
            run_district(backend, config, DAY, 36, on_hour=kill_at_hour_5)
    finally:
        backend.close()


def test_es_generation_is_the_same_on_every_backend(small: synth.SyntheticDistrict) -> None:
    """The ES's perturbations run as scenarios over the shards: a generation moves theta identically whether the
    shards are local or in worker processes, and its returns are the rollouts' scores."""
    from tclflex.aggregator import es

    config = ScaleConfig()
    layout = ClassPolicyLayout(12, small.base_index, small.share_weight, 36)
    es_config = es.ESConfig(learning_rate=0.01, sigma=0.01, population=4, antithetic=True)
    starts = training_day_starts(small.base.month, 1)
    assert (small.base.month[starts] % 2 == 1).all()
    hours = slice(int(starts[3]), int(starts[3]) + 24)
    thetas = []
    for name, shards in (("local", 1), ("processes", 2)):
        backend = make_backend(name, small, shards, config)
        try:
            gen = es_generation(
                backend, config, es.init(layout.initial_theta()), es_config, np.random.default_rng(5), hours, 36
            )
            eps = np.random.default_rng(5).standard_normal((4, layout.size))
            eps[1::2] = -eps[0::2]
            run = run_district(backend, config, hours, 36, thetas=layout.initial_theta()[None] + 0.01 * eps)
        finally:
            backend.close()
        np.testing.assert_array_equal(gen.returns, -run.scores / 100)
        assert gen.state.updates == 1 and not np.array_equal(gen.state.theta, layout.initial_theta())
        thetas.append(gen.state.theta)
    np.testing.assert_array_equal(thetas[0], thetas[1])


def test_cli_synth_and_scale(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "district"
    assert main(["data", "synth", "--buildings", "30", "--seed", "2", "--out", str(folder)]) == 0
    out = tmp_path / "out"
    code = main(["scale", "--district", str(folder), "--backend", "processes", "--shards", "2", "--hours",
                 "4344:4392", "--apportion", "flexibility", "--es-generations", "1", "--es-population", "4",
                 "--out", str(out), "--json"])  # fmt: skip
    assert code == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    stored = json.loads((out / "result.json").read_text())
    assert printed["score"] == stored["score"] and stored["n_buildings"] == 30
    net = np.loadtxt(out / "net.csv", delimiter=",", skiprows=1)
    assert net.shape == (48, 3)
    assert (out / "es.csv").read_text().count("\n") == 2
    # the same pass on the local backend scores the same (theta after the same ES generation)
    assert main(["scale", "--district", str(folder), "--hours", "4344:4392", "--apportion", "flexibility",
                 "--es-generations", "1", "--es-population", "4", "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["score"] == stored["score"]
    assert main(["scale", "--district", str(tmp_path / "nowhere")]) == 2
    assert "file not found" in capsys.readouterr().err
    assert main(["data", "synth", "--buildings", "3", "--zones", "1,x", "--out", str(tmp_path / "x")]) == 2
    assert main(["scale", "--district", str(folder), "--shards", "31", "--hours", "0:24"]) == 2
    assert "shards must be in 1..30" in capsys.readouterr().err
    assert main(["scale", "--district", str(folder), "--hours", "0:24", "--early-parameter-fits"]) == 2
    assert "early_parameter_fits needs parameter_estimator = 'least-squares'" in capsys.readouterr().err


MEAN_SHIFT = """
import numpy as np


class EveryoneHalf:
    \"\"\"Ask each building for half its own past hour's no-storage demand minus its current forecast, read
    building by building (the per-building fields of the observation).\"\"\"

    needs_flexibility = False

    def __init__(self, context):
        self.n, self.t = context.n_buildings, context.horizon_h
        self.checked = 0

    def plan(self, observation):
        past, forecast = observation.past_net_kwh, observation.forecast_net_kwh
        assert past.shape == (self.n, self.t) and forecast.shape == (self.n, 2 * self.t)
        sums = np.nansum(past, axis=0), observation.district_past_net_kwh
        assert np.allclose(sums[0][np.isfinite(sums[1])], sums[1][np.isfinite(sums[1])], rtol=1e-6, atol=1e-4)
        last = np.nan_to_num(past[:, -1:])
        return (0.5 * (last - forecast[:, : self.t]))[None]

    def record(self, district_net_kwh):
        pass

    def end_of_day(self, outcome):
        pass


class NoShift(EveryoneHalf):
    def plan(self, observation):
        return np.zeros((1, self.n, self.t))
"""


def test_a_users_aggregator_runs_through_tclflex_scale(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``tclflex scale --aggregator module:Class``: requests of 0 give the synthetic district's no-storage load hour
    for hour (computed here from its physics); an aggregator that reads every building's past and forecast runs
    on two worker processes and gives the local backend's result bit for bit."""
    (tmp_path / "scale_aggregators.py").write_text(MEAN_SHIFT)
    monkeypatch.syspath_prepend(str(tmp_path))
    folder = tmp_path / "district"
    district = synth.generate(12, 4)
    synth.save(district, folder)
    hours = "4344:4380"
    argv = ["scale", "--district", str(folder), "--hours", hours, "--json"]
    out = tmp_path / "none"
    assert main([*argv, "--aggregator", "scale_aggregators:NoShift", "--out", str(out)]) == 0
    net = np.loadtxt(out / "net.csv", delimiter=",", skiprows=1)
    idle = district.physics(np.arange(4344, 4380)).idle_net_kwh.sum(axis=1)
    np.testing.assert_allclose(net[:, 1], idle, rtol=0, atol=1e-5)
    scores = []
    for backend in ("local", "processes"):
        assert main([*argv, "--aggregator", "scale_aggregators:EveryoneHalf", "--backend", backend,
                     "--shards", "2"]) == 0  # fmt: skip
        scores.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["score"])
    assert scores[0] == scores[1]
    assert main([*argv, "--aggregator", "scale_aggregators:Missing"]) == 2
    assert "cannot be imported" in capsys.readouterr().err


def test_online_es_and_parameter_learning_at_scale_are_the_same_on_every_backend(
    small: synth.SyntheticDistrict,
) -> None:
    """The paper's online ES (a perturbation a day) and the buildings' parameter learning from a perturbed start,
    over three days: one local shard and two worker processes give the same loads, the same final theta and the
    same learned kappa; the ES moved theta and the learning moved kappa."""
    from tclflex.aggregator import es
    from tclflex.control.parameters import ModelParameters
    from tclflex.scale.run import online_filter
    from tclflex.scale.shard import true_parameters

    config = ScaleConfig(learn_parameters=True, parameter_spread=0.2)
    es_config = es.ESConfig(learning_rate=0.01, sigma=0.01, population=2, antithetic=True)
    hours = slice(4344, 4344 + 72)
    truth = true_parameters(small).values
    initial = ModelParameters.perturbed(truth, np.random.default_rng(3), 0.2).values
    results = []
    for name, shards in (("local", 1), ("processes", 2)):
        backend = make_backend(name, small, shards, config)
        try:
            builder = online_filter(None, es_config, np.random.default_rng(9), False)
            run = run_district(backend, config, hours, 36, aggregator=builder, initial_kappa=initial)
            kappa = np.concatenate(backend.call("parameters", [()] * backend.n_shards))
        finally:
            backend.close()
        assert run.aggregator is not None
        results.append((run.district_net_kwh, run.aggregator.theta, kappa))  # type: ignore[attr-defined]
    for a, b in zip(results[0], results[1], strict=True):
        np.testing.assert_array_equal(a, b)
    theta, kappa = results[0][1], results[0][2]
    layout = ClassPolicyLayout(12, small.base_index, small.share_weight, 36)
    assert not np.array_equal(theta, layout.initial_theta())  # one ES update after two days
    assert np.abs(kappa - initial).max() > 0  # kappa learned


def test_least_squares_learning_in_the_shards(small: synth.SyntheticDistrict) -> None:
    """``parameter_estimator="least-squares"`` reaches the shards' controllers: a day of a synthetic district from
    kappa 20 % off gives every building's kappa to 1e-6 (the model is the simulator's physics), and with
    ``early_parameter_fits`` twelve hours do."""
    from tclflex.control.parameters import ModelParameters
    from tclflex.scale.run import online_filter
    from tclflex.scale.shard import true_parameters

    truth = true_parameters(small).values
    initial = ModelParameters.perturbed(truth, np.random.default_rng(3), 0.2).values
    has = np.column_stack([np.ones((truth.shape[0], 4), dtype=bool), np.repeat(small.has_tank[:, 1:], 3, axis=1)])
    for early, n_hours in ((False, 25), (True, 12), (False, 12)):
        config = ScaleConfig(learn_parameters=True, parameter_spread=0.2, parameter_estimator="least-squares",
                             early_parameter_fits=early)  # fmt: skip
        backend = make_backend("local", small, 1, config)
        try:
            aggregator = online_filter(None, None, np.random.default_rng(9), False)
            run_district(backend, config, slice(4344, 4344 + n_hours), 36, aggregator=aggregator,
                         initial_kappa=initial)  # fmt: skip
            kappa = np.concatenate(backend.call("parameters", [()] * backend.n_shards))
        finally:
            backend.close()
        if early or n_hours > 24:
            np.testing.assert_allclose(kappa[has], truth[has], rtol=1e-6)
        else:
            np.testing.assert_array_equal(kappa, initial)
    with pytest.raises(ConfigError, match="parameter_estimator must be one of 'adagrad', 'least-squares'"):
        ScaleConfig(parameter_estimator="adam")
    with pytest.raises(ConfigError, match="early_parameter_fits needs parameter_estimator = 'least-squares', got 'ad"):
        ScaleConfig(early_parameter_fits=True)


def test_sharded_mpc_equals_the_single_district_mpc(tmp_path: Path) -> None:
    """Nine synthetic copies of zone 1 (no transformation), each its own class: the sharded coordinator's mpc
    (its batteries pooled by class, so one building a pool, gathered from three shards) follows the trajectory of
    run_scheme's mpc on the exported data (oracle forecasts, the same cost reference, tank by tank)."""
    from tclflex.aggregator.mpc import CostReference
    from tclflex.baselines import rbc_actions
    from tclflex.scale.run import mpc_builder
    from tclflex.scheme.offline_es import training_district
    from tclflex.sim import simulate

    district, data = _zone1_copies(tmp_path)
    hours = slice(4344, 4368)
    config = RunConfig(
        forecaster="oracle", es_enabled=False, aggregator="mpc", mpc_horizon_h=24,
        buildings=BuildingsConfig(learn_parameters=False, parameter_spread=0.0),
    )  # fmt: skip
    ref = run_scheme(build_district(data), hours, config, 0, training_net_demand(no_storage_net_kwh(data), data.month),
                     training_data=data)  # fmt: skip
    train = training_district(data)
    reference = CostReference.from_rbc_load(simulate(train, rbc_actions(train.data.hour, 9)).district_net_kwh[0])
    backend = make_backend("local", district, 3, ScaleConfig())
    try:
        builder = mpc_builder(reference, 24, None, None, np.random.default_rng(0), flexibility=False)
        run = run_district(backend, ScaleConfig(), hours, 9, aggregator=builder)
    finally:
        backend.close()
    assert run.aggregator.planner.failures == 0
    # the same plans while the metered loads agree to the fixed-point sums' rounding; from then on the LP, whose
    # optimum is degenerate, may reach another vertex of it: the trajectories stay within 0.5 % of each other (a
    # battery, forecast or pool out of place moves them by 10-50 kWh from the first hour)
    np.testing.assert_allclose(run.district_net_kwh[0, :2], ref.district_net_kwh[:2], rtol=1e-7)
    np.testing.assert_allclose(run.district_net_kwh[0], ref.district_net_kwh, rtol=5e-3)
    assert abs(run.scores[0] - ref.evaluation.score) < 0.2


def test_the_rbc_over_the_training_months_is_the_runs_rbc_twin(small: synth.SyntheticDistrict) -> None:
    """``Shard.rbc_training_net`` (the mpc's cost reference) over January, expanded a few hours at a time, is the
    RBC twin a run from hour 0 meters; the sharded sum is the single shard's."""
    from tclflex.scale.run import rbc_training_reference
    from tclflex.scale.shard import Shard

    shard = Shard(small, ScaleConfig(), len(small.base.names))
    net = from_fixed(shard.rbc_training_net(chunk_h=7))
    assert net.size == int((small.base.month % 2 == 1).sum())
    backend = make_backend("local", small, 1, ScaleConfig())
    try:
        run = run_district(backend, ScaleConfig(), slice(0, 30), len(small.base.names))
        one = rbc_training_reference(backend)
    finally:
        backend.close()
    np.testing.assert_allclose(net[:30], run.rbc_net_kwh, rtol=1e-12)
    backend = make_backend("local", small, 3, ScaleConfig())
    try:
        assert rbc_training_reference(backend) == one
    finally:
        backend.close()


def test_the_sharded_step_time_counts_the_plan_once(small: synth.SyntheticDistrict) -> None:
    """An aggregator that takes 20 ms to plan each hour: the step's split holds it in the aggregator's part, and the
    wall per step, times the hours, is no more than the run took (the plan, timed between the observation and the
    act, is not added to the wall a second time)."""
    import time

    class SlowZeros:
        needs_flexibility = False

        def plan(self, observation: object) -> np.ndarray:
            time.sleep(0.02)
            return np.zeros((1, small.n_buildings, 12))

        def record(self, district_net_kwh: np.ndarray) -> None:
            pass

        def end_of_day(self, outcome: object) -> None:
            pass

    backend = make_backend("local", small, 2, ScaleConfig())
    try:
        t0 = time.perf_counter()
        run = run_district(backend, ScaleConfig(), slice(4344, 4354), len(small.base.names),
                           aggregator=lambda _context, _layout: SlowZeros())  # fmt: skip
        elapsed = time.perf_counter() - t0
    finally:
        backend.close()
    per_step = run.seconds_per_step
    assert per_step["aggregator"] >= 0.02
    assert per_step["wall"] >= per_step["aggregator"] + per_step["shards"] - 1e-9
    assert 10 * per_step["wall"] <= elapsed


def test_cli_scale_with_the_mpc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``tclflex scale --aggregator mpc``: a day of a small district beats the RBC and writes its files; every
    grouping runs; the ES with it, a window shorter than its pool-by-pool hours and an unknown grouping are refused
    with one line and exit code 2."""
    folder = tmp_path / "district"
    synth.save(synth.generate(30, 5), folder)
    argv = ["scale", "--district", str(folder), "--hours", "4344:4368", "--aggregator", "mpc", "--json"]
    scores = {}
    for groups in ("class-shift", "class", "building"):
        out = tmp_path / groups
        assert main([*argv, "--mpc-groups", groups, "--out", str(out)]) == 0
        result = json.loads((out / "result.json").read_text())
        assert result["job"]["aggregator"] == "mpc" and result["job"]["mpc_groups"] == groups
        scores[groups] = result["score"]
        capsys.readouterr()
    assert max(scores.values()) < 100.0, scores
    for extra, message in ((["--es-online"], "without the ES"), (["--mpc-horizon", "6"], "mpc_tank_hours"),
                           (["--mpc-tank-hours", "40"], "mpc_tank_hours")):  # fmt: skip
        assert main([*argv, *extra]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1, err
    with pytest.raises(SystemExit):
        main([*argv, "--mpc-groups", "street"])
