"""Synthetic districts of N buildings made from the 36 real ones, stored compactly, expanded hour by hour.

A synthetic building n is a transformation of a base building b(n) of the bundled zones:

    Q_n^k(t) = a_n^k * (1 + r_n u(n, d(t), k)) * Q_b^k((t + s_n) mod H)     k = cooling, hot water, equipment

with s_n an integer shift [h], a_n^k = size_n * jitter_n^k a scale per series, d(t) = t // 24 the day, and
u in [-1, 1) a counter-based hash of (seed, n, day, k) (splitmix64), so that any hour of any building is
computed in O(1) from the base series and a few numbers per building; r_n is the daily noise amplitude. Solar
generation per kW and the outdoor temperature are the base zone's, unshifted. Tanks: the base's capacity
ratios x a factor; PV: the base's kW x size x a factor (a base without PV stays without); the device
efficiencies and tank losses are the base's. Heat pumps, heaters and tanks are autosized as
:func:`tclflex.sim.build_district` does, on the whole year of the synthetic series, streamed once at
generation.

Stored: the base series once in float32 (36 buildings x 8,760 h x 3 series, and the zones' solar and
temperature), plus the per-building numbers; 100,000 buildings take about 15 MB. Hours are expanded in float32
(:meth:`SyntheticDistrict.expand`) and turned into the dynamics' float64 arrays (:meth:`physics`) as a run
goes; the full (N, H) series are never materialised. Everything follows from the seed.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from tclflex.core.errors import ConfigError, DataError
from tclflex.core.physics import carnot_cop
from tclflex.core.types import FloatArray, IntArray
from tclflex.data import ZONES, DistrictData, load_zone, schema
from tclflex.sim import devices

Float32Array = NDArray[np.float32]

FORMAT_VERSION = 1
SPEC_FILE = "district.npz"
META_FILE = "district.json"
#: The three load series of every base building, in the order of ``BaseSeries.loads``.
LOAD_SERIES: tuple[str, ...] = (schema.COOLING_LOAD, schema.DHW_LOAD, schema.NON_SHIFTABLE)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_MIX3 = np.uint64(0xD6E8FEB86659FD93)


@numba.njit(cache=True, nogil=True)
def _unit(seed: np.uint64, building: int, day: int, series: int) -> float:
    """u in [-1, 1), a splitmix64 hash of (seed, building, day, series)."""
    x = seed * _GOLDEN
    x ^= np.uint64(building) * _MIX1
    x ^= np.uint64(day) * _MIX2
    x ^= np.uint64(series + 1) * _MIX3
    x ^= x >> np.uint64(30)
    x *= _MIX1
    x ^= x >> np.uint64(27)
    x *= _MIX2
    x ^= x >> np.uint64(31)
    return float(x >> np.uint64(11)) * (2.0 / 9007199254740992.0) - 1.0


@numba.njit(cache=True, nogil=True, parallel=True)
def _expand_kernel(
    hours: IntArray,  # (M,) absolute hours, clamped to the data
    n_hours: int,
    seed: np.uint64,
    building_id: IntArray,  # (N,)
    base_index: IntArray,  # (N,)
    base_zone: IntArray,  # (Nb,)
    shift_h: IntArray,  # (N,)
    load_scale: FloatArray,  # (N, 3)
    daily_noise: FloatArray,  # (N,)
    loads: Float32Array,  # (3, Nb, H)
    solar: Float32Array,  # (Z, H)
    t_out: FloatArray,  # (Z, H)
    out_loads: Float32Array,  # (M, N, 3)
    out_solar: Float32Array,  # (M, N)
    out_t_out: FloatArray,  # (M, N)
) -> None:
    n_build = building_id.shape[0]
    for n in numba.prange(n_build):
        b = base_index[n]
        z = base_zone[b]
        for m in range(hours.shape[0]):
            t = min(max(hours[m], 0), n_hours - 1)
            src = (t + shift_h[n] + n_hours) % n_hours
            day = t // 24
            for k in range(3):
                factor = 1.0 + daily_noise[n] * _unit(seed, building_id[n], day, k)
                out_loads[m, n, k] = load_scale[n, k] * factor * np.float64(loads[k, b, src])
            out_solar[m, n] = solar[z, t]
            out_t_out[m, n] = t_out[z, t]


@dataclass(frozen=True)
class BaseSeries:
    """The real buildings the synthetic ones are made from, stored once.

    Attributes:
        zones: the climate zones used, in order; ``base_zone`` indexes this tuple.
        names: (Nb,) "zone/building" of each base building.
        base_zone: (Nb,) index of each base building's zone.
        loads: (3, Nb, H) float32 cooling, hot-water and equipment series ``LOAD_SERIES`` [kWh].
        solar_per_kw: (Z, H) float32 generation per kW installed [W/kW].
        outdoor_temperature_c: (Z, H) float64 (small: one series per zone).
        month, hour, day_type, daylight_savings: (H,) the calendar (the zones share it).
        attributes: (Nb, 8) technical efficiency, T_target [C], heater efficiency, cooling and DHW tank losses
            [1/h], cooling and DHW tank capacity ratios [h], PV [kW].
        building_type: (Nb,) the base buildings' types.
    """

    zones: tuple[int, ...]
    names: tuple[str, ...]
    base_zone: IntArray
    loads: Float32Array
    solar_per_kw: Float32Array
    outdoor_temperature_c: FloatArray
    month: IntArray
    hour: IntArray
    day_type: IntArray
    daylight_savings: IntArray
    attributes: FloatArray
    building_type: IntArray

    @property
    def n_hours(self) -> int:
        return int(self.month.shape[0])


def base_series(zones: tuple[int, ...] = ZONES) -> BaseSeries:
    """The bundled zones' buildings as base series."""
    if not zones or any(z not in ZONES for z in zones) or len(set(zones)) != len(zones):
        raise ConfigError(f"zones must be distinct values of {ZONES}, got {zones}")
    data = [load_zone(z) for z in zones]
    first = data[0]
    loads, attrs, names, base_zone, types = [], [], [], [], []
    for zi, (z, d) in enumerate(zip(zones, data, strict=True)):
        loads.append(np.stack([d.building_series(c).T for c in LOAD_SERIES]))  # (3, 9, H)
        for x in d.buildings:
            names.append(f"{z}/{x.name}")
            base_zone.append(zi)
            types.append(x.building_type)
            attrs.append(
                [
                    x.heat_pump_technical_efficiency,
                    x.heat_pump_t_target_cooling_c,
                    x.heater_efficiency,
                    x.cooling_tank_loss_per_h,
                    x.dhw_tank_loss_per_h,
                    x.cooling_tank_capacity_ratio,
                    x.dhw_tank_capacity_ratio,
                    x.pv_installed_kw,
                ]
            )
    return BaseSeries(
        zones=tuple(zones),
        names=tuple(names),
        base_zone=np.array(base_zone, dtype=np.int64),
        loads=np.ascontiguousarray(np.concatenate(loads, axis=1), dtype=np.float32),
        solar_per_kw=np.stack([d.building_series(schema.SOLAR_PER_KW)[:, 0] for d in data]).astype(np.float32),
        outdoor_temperature_c=np.stack([d.weather_series(schema.OUTDOOR_TEMPERATURE) for d in data]),
        month=np.array(first.month),
        hour=np.array(first.hour),
        day_type=np.array(first.day_type),
        daylight_savings=np.array(first.daylight_savings),
        attributes=np.array(attrs, dtype=np.float64),
        building_type=np.array(types, dtype=np.int64),
    )


@dataclass(frozen=True)
class SynthOptions:
    """How far synthetic buildings stray from their base (uniform draws unless said otherwise).

    Attributes:
        max_shift_h: the load profiles are shifted by an integer in [-max_shift_h, max_shift_h] hours.
        size_range: a building's size factor (all three loads and its PV).
        series_jitter: each load series' own factor in [1 - j, 1 + j].
        daily_noise: the amplitude r of each day's factor 1 + r u, u in [-1, 1).
        tank_ratio_range: factor on the base's tank capacity ratios.
        pv_range: factor on the base's PV (times the size).
    """

    max_shift_h: int = 3
    size_range: tuple[float, float] = (0.5, 1.5)
    series_jitter: float = 0.1
    daily_noise: float = 0.1
    tank_ratio_range: tuple[float, float] = (0.5, 1.5)
    pv_range: tuple[float, float] = (0.5, 1.5)

    def __post_init__(self) -> None:
        if self.max_shift_h < 0 or self.max_shift_h > 24 * 7:
            raise ConfigError(f"max_shift_h must be in 0..168, got {self.max_shift_h}")
        for name in ("size_range", "tank_ratio_range", "pv_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(f"{name} must be 0 <= low <= high, got {(lo, hi)}")
        if not 0 <= self.series_jitter < 1 or not 0 <= self.daily_noise < 1:
            raise ConfigError("series_jitter and daily_noise must lie in [0, 1)")


@dataclass(frozen=True)
class SyntheticDistrict:
    """N synthetic buildings (or a shard of them: ``building_id`` keeps their global numbers).

    Attributes:
        seed: the generator's seed (also the hash key of the daily noise).
        base: the base series.
        building_id: (N,) global number of each building (0-based).
        base_index: (N,) its base building.
        shift_h: (N,) the shift of its load profiles [h].
        load_scale: (N, 3) the factors a^k of its cooling, hot-water and equipment loads.
        daily_noise: (N,) the amplitude r of its daily factors.
        attributes: (N, 8) as ``BaseSeries.attributes``, with its own tank ratios and PV.
        nominal_power_kw: (N, 2) heat pump and heater power, autosized on its year.
        capacity_kwh: (N, 2) tank capacities.
        has_tank: (N, 2) which tanks exist (a ratio > 0 and some load).
        share_weight: (N,) its positive no-storage net demand over the odd (training) months, divided by the
            district's mean of it: the paper's initial apportioning weight (dimensionless, mean 1).
    """

    seed: int
    base: BaseSeries
    building_id: IntArray
    base_index: IntArray
    shift_h: IntArray
    load_scale: FloatArray
    daily_noise: FloatArray
    attributes: FloatArray
    nominal_power_kw: FloatArray
    capacity_kwh: FloatArray
    has_tank: NDArray[np.bool_]
    share_weight: FloatArray

    @property
    def n_buildings(self) -> int:
        return int(self.building_id.shape[0])

    @property
    def n_hours(self) -> int:
        return self.base.n_hours

    @property
    def loss_per_h(self) -> FloatArray:
        return np.ascontiguousarray(self.attributes[:, 3:5])

    @property
    def pv_kw(self) -> FloatArray:
        return np.ascontiguousarray(self.attributes[:, 7])

    def subset(self, index: IntArray) -> SyntheticDistrict:
        """The buildings ``index`` (a shard), with the same base series and global numbers."""
        per_building = {f.name: getattr(self, f.name)[index] for f in fields(self) if f.name not in ("seed", "base")}
        return replace(self, **per_building)

    def expand(self, hours: IntArray) -> tuple[Float32Array, Float32Array, FloatArray]:
        """(M, N, 3) loads (``LOAD_SERIES``) and (M, N) solar per kW in float32, and (M, N) the outdoor
        temperature, of the given absolute hours (clamped to the data's first and last hour)."""
        h = np.ascontiguousarray(hours, dtype=np.int64)
        m, n = h.shape[0], self.n_buildings
        loads = np.empty((m, n, 3), dtype=np.float32)
        solar = np.empty((m, n), dtype=np.float32)
        t_out = np.empty((m, n), dtype=np.float64)
        _expand_kernel(
            h, self.n_hours, np.uint64(self.seed), self.building_id, self.base_index, self.base.base_zone,
            self.shift_h, self.load_scale, self.daily_noise, self.base.loads, self.base.solar_per_kw,
            self.base.outdoor_temperature_c, loads, solar, t_out,
        )  # fmt: skip
        return loads, solar, t_out

    def physics(self, hours: IntArray) -> HourlyPhysics:
        """The dynamics' float64 arrays for the given hours (the formulas of ``build_district``)."""
        loads32, solar32, t_out = self.expand(hours)
        loads = loads32.astype(np.float64)
        a = self.attributes
        cop = carnot_cop(t_out, a[None, :, 0], a[None, :, 1])
        heater = np.broadcast_to(a[None, :, 2], cop.shape)
        efficiency = np.stack([cop, heater], axis=-1)
        thermal = np.ascontiguousarray(loads[..., :2])
        pv = self.pv_kw[None, :] * solar32.astype(np.float64) / 1000.0
        non_shiftable = np.ascontiguousarray(loads[..., 2])
        idle_net = thermal[..., 0] / cop + thermal[..., 1] / heater + non_shiftable - pv
        return HourlyPhysics(
            thermal_load_kwh=thermal,
            efficiency=efficiency,
            max_supply_kwh=self.nominal_power_kw[None] * efficiency,
            non_shiftable_kwh=non_shiftable,
            pv_kwh=pv,
            idle_net_kwh=idle_net,
            outdoor_temperature_c=t_out,
        )

    def summary(self) -> dict[str, Any]:
        return {
            "n_buildings": self.n_buildings,
            "seed": self.seed,
            "zones": list(self.base.zones),
            "tanks": {"cooling": int(self.has_tank[:, 0].sum()), "dhw": int(self.has_tank[:, 1].sum())},
            "pv_kw_total": float(self.pv_kw.sum()),
            "capacity_kwh_total": [float(x) for x in self.capacity_kwh.sum(axis=0)],
        }


@dataclass(frozen=True)
class HourlyPhysics:
    """A synthetic district's dynamics over M hours, float64 (arrays (M, N, ...)); ``idle_net_kwh`` is each
    building's no-storage net electricity (Eq. (3)), ``outdoor_temperature_c`` its zone's."""

    thermal_load_kwh: FloatArray
    efficiency: FloatArray
    max_supply_kwh: FloatArray
    non_shiftable_kwh: FloatArray
    pv_kwh: FloatArray
    idle_net_kwh: FloatArray
    outdoor_temperature_c: FloatArray


Progress = Callable[[int, int], None]


def generate(
    n_buildings: int,
    seed: int,
    zones: tuple[int, ...] = ZONES,
    options: SynthOptions | None = None,
    *,
    progress: Progress | None = None,
    chunk_hours: int = 24 * 7,
) -> SyntheticDistrict:
    """N synthetic buildings from the zones' base buildings (see the module docstring), reproducible from seed.

    The autosizing pass streams the year in chunks of ``chunk_hours``; ``progress(hours done, hours)``.
    """
    if n_buildings < 1:
        raise ConfigError(f"the number of buildings must be at least 1, got {n_buildings}")
    if seed < 0:
        raise ConfigError(f"the seed must be non-negative, got {seed}")
    opt = options or SynthOptions()
    base = base_series(zones)
    rng = np.random.default_rng(seed)
    n_base = len(base.names)
    base_index = rng.integers(0, n_base, size=n_buildings)
    shift = rng.integers(-opt.max_shift_h, opt.max_shift_h + 1, size=n_buildings)
    size = rng.uniform(*opt.size_range, size=n_buildings)
    jitter = rng.uniform(1 - opt.series_jitter, 1 + opt.series_jitter, size=(n_buildings, 3))
    tank_factor = rng.uniform(*opt.tank_ratio_range, size=(n_buildings, 2))
    pv_factor = rng.uniform(*opt.pv_range, size=n_buildings)
    attributes = base.attributes[base_index].copy()
    attributes[:, 5:7] *= tank_factor
    attributes[:, 7] *= size * pv_factor
    district = SyntheticDistrict(
        seed=seed,
        base=base,
        building_id=np.arange(n_buildings, dtype=np.int64),
        base_index=base_index.astype(np.int64),
        shift_h=shift.astype(np.int64),
        load_scale=size[:, None] * jitter,
        daily_noise=np.full(n_buildings, opt.daily_noise),
        attributes=attributes,
        nominal_power_kw=np.zeros((n_buildings, 2)),
        capacity_kwh=np.zeros((n_buildings, 2)),
        has_tank=np.zeros((n_buildings, 2), dtype=np.bool_),
        share_weight=np.zeros(n_buildings),
    )
    return size_devices(district, progress=progress, chunk_hours=chunk_hours)


def size_devices(
    district: SyntheticDistrict, *, progress: Progress | None = None, chunk_hours: int = 24 * 7
) -> SyntheticDistrict:
    """Autosize heat pumps, heaters and tanks on the district's whole year (``build_district``'s rules), and
    compute each building's training share; one streaming pass over the hours."""
    n, h = district.n_buildings, district.n_hours
    no_devices = replace(district, nominal_power_kw=np.ones((n, 2)))
    peak_electric = np.zeros((n, 2))
    peak_load = np.zeros((n, 2))
    share = np.zeros(n)
    odd = district.base.month % 2 == 1
    for first in range(0, h, chunk_hours):
        hours = np.arange(first, min(h, first + chunk_hours))
        p = no_devices.physics(hours)
        for k in range(2):
            peak_electric[:, k] = np.maximum(
                peak_electric[:, k], devices.autosize_nominal_power_kw(p.thermal_load_kwh[..., k], p.efficiency[..., k])
            )
        peak_load = np.maximum(peak_load, p.thermal_load_kwh.max(axis=0))
        share += np.clip(p.idle_net_kwh[odd[hours]], 0.0, None).sum(axis=0)
        if progress is not None:
            progress(int(hours[-1]) + 1, h)
    if not share.mean() > 0:
        raise ConfigError("the district has no positive no-storage demand in the training months")
    ratio = district.attributes[:, 5:7]
    capacity = np.stack([devices.tank_capacity_kwh(peak_load[None, :, k], ratio[:, k]) for k in range(2)], axis=-1)
    return replace(
        district,
        nominal_power_kw=peak_electric,
        capacity_kwh=capacity,
        has_tank=(ratio > 0) & (peak_load > 0),
        share_weight=share / share.mean(),
    )


_PER_BUILDING = ("building_id", "base_index", "shift_h", "load_scale", "daily_noise", "attributes",
                 "nominal_power_kw", "capacity_kwh", "has_tank", "share_weight")  # fmt: skip
_BASE_ARRAYS = ("base_zone", "loads", "solar_per_kw", "outdoor_temperature_c", "month", "hour", "day_type",
                "daylight_savings", "attributes", "building_type")  # fmt: skip


def save(district: SyntheticDistrict, folder: str | Path) -> Path:
    """Write ``district.npz`` (every array) and ``district.json`` (what it is, readable) into ``folder``."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {f"base_{k}": getattr(district.base, k) for k in _BASE_ARRAYS}
    arrays |= {k: getattr(district, k) for k in _PER_BUILDING}
    tmp = out / (SPEC_FILE + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out / SPEC_FILE)
    meta = {
        "format_version": FORMAT_VERSION,
        "kind": "tclflex synthetic district",
        "base_names": list(district.base.names),
        **district.summary(),
    }
    (out / META_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return out


def load(folder: str | Path) -> SyntheticDistrict:
    """Read a folder written by :func:`save`; a missing or inconsistent file raises DataError naming it."""
    path = Path(folder)
    meta_path, spec_path = path / META_FILE, path / SPEC_FILE
    for p in (meta_path, spec_path):
        if not p.is_file():
            raise DataError(f"{p}: file not found (write one with `tclflex data synth --out {path}`)")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if meta.get("format_version") != FORMAT_VERSION:
            raise DataError(f"{meta_path}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
        with np.load(spec_path) as z:
            arrays = {k: np.array(z[k]) for k in z.files}
        base = BaseSeries(
            zones=tuple(int(x) for x in meta["zones"]),
            names=tuple(str(x) for x in meta["base_names"]),
            **{k: arrays[f"base_{k}"] for k in _BASE_ARRAYS},
        )
        district = SyntheticDistrict(seed=int(meta["seed"]), base=base, **{k: arrays[k] for k in _PER_BUILDING})
    except (KeyError, ValueError, OSError, TypeError) as exc:
        raise DataError(f"{path}: not a readable synthetic district ({exc})") from exc
    n = district.n_buildings
    if n != meta["n_buildings"] or any(getattr(district, k).shape[0] != n for k in _PER_BUILDING):
        raise DataError(f"{spec_path}: per-building arrays do not all have {meta['n_buildings']} rows")
    if base.loads.shape != (3, len(base.names), base.n_hours) or (base.base_zone >= len(base.zones)).any():
        raise DataError(f"{spec_path}: the base series do not match {meta_path}")
    return district


def export_csv(district: SyntheticDistrict, folder: str | Path, max_buildings: int = 200) -> list[Path]:
    """Write the ``--data DIR`` layout, one folder per zone (``zone_Z``) with the buildings of that zone's base
    buildings (the layout has one weather file per district). The weather is the zone's bundled one; the
    columns the dynamics do not read (indoor temperature, humidity, unmet setpoint) are written as 0."""
    if district.n_buildings > max_buildings:
        raise ConfigError(f"CSV export is for small districts: {district.n_buildings} > {max_buildings} buildings")
    out = Path(folder)
    h = district.n_hours
    loads, solar, _ = district.expand(np.arange(h))
    zone_of = district.base.base_zone[district.base_index]
    written = []
    for zi, zone in enumerate(district.base.zones):
        members = np.flatnonzero(zone_of == zi)
        if members.size == 0:
            continue
        folder_z = out / f"zone_{zone}"
        folder_z.mkdir(parents=True, exist_ok=True)
        weather = load_zone(zone)
        _write_weather(folder_z / schema.WEATHER_FILE, weather)
        attributes: dict[str, Any] = {}
        for n in members:
            name = f"Building_{int(district.building_id[n]) + 1}"
            file_name = f"{name}.csv"
            a = district.attributes[n]
            attributes[name] = {
                "File_Name": file_name,
                "Building_Type": int(district.base.building_type[district.base_index[n]]),
                "Solar_Power_Installed(kW)": float(a[7]),
                "Heat_Pump": {"nominal_power": "autosize", "technical_efficiency": float(a[0]),
                              "t_target_cooling": float(a[1])},
                "Electric_Water_Heater": {"nominal_power": "autosize", "efficiency": float(a[2])},
                "Chilled_Water_Tank": {"capacity": float(a[5]), "loss_coefficient": float(a[3])},
                "DHW_Tank": {"capacity": float(a[6]), "loss_coefficient": float(a[4])},
            }  # fmt: skip
            series: dict[str, NDArray[Any]] = {
                schema.INDOOR_TEMPERATURE: np.zeros(h),
                schema.UNMET_SETPOINT: np.zeros(h),
                schema.INDOOR_HUMIDITY: np.zeros(h),
                schema.NON_SHIFTABLE: loads[:, n, 2],
                schema.DHW_LOAD: loads[:, n, 1],
                schema.COOLING_LOAD: loads[:, n, 0],
                schema.SOLAR_PER_KW: solar[:, n],
            }
            _write_building(folder_z / file_name, weather, series)
        (folder_z / schema.ATTRIBUTES_FILE).write_text(json.dumps(attributes, indent=2) + "\n", encoding="utf-8")
        written.append(folder_z)
    return written


def _write_weather(path: Path, data: DistrictData) -> None:
    lines = [",".join(schema.WEATHER_COLUMNS)]
    lines += [",".join(repr(float(v)) for v in row) for row in data.weather]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _write_building(path: Path, data: DistrictData, series: dict[str, NDArray[Any]]) -> None:
    calendar = np.column_stack([data.month, data.hour, data.day_type, data.daylight_savings])
    values = np.column_stack([np.asarray(series[c], dtype=np.float64) for c in schema.BUILDING_SERIES])
    lines = [",".join(schema.BUILDING_COLUMNS)]
    lines += [
        ",".join([*(str(int(c)) for c in cal), *(repr(float(v)) for v in row)])
        for cal, row in zip(calendar, values, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
