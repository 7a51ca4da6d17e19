"""Column names of a district folder (the ``--data DIR`` layout, which the bundled zones also use)."""

from __future__ import annotations

MONTH = "Month"
HOUR = "Hour"
DAY_TYPE = "Day Type"
DAYLIGHT_SAVINGS = "Daylight Savings Status"
INDOOR_TEMPERATURE = "Indoor Temperature [C]"
UNMET_SETPOINT = "Average Unmet Cooling Setpoint Difference [C]"
INDOOR_HUMIDITY = "Indoor Relative Humidity [%]"
NON_SHIFTABLE = "Equipment Electric Power [kWh]"
DHW_LOAD = "DHW Heating [kWh]"
COOLING_LOAD = "Cooling Load [kWh]"
SOLAR_PER_KW = "Solar Generation [W/kW]"

#: Integer calendar columns of every building CSV.
TIME_COLUMNS: tuple[str, ...] = (MONTH, HOUR, DAY_TYPE, DAYLIGHT_SAVINGS)
#: Real-valued columns of every building CSV, in the order of ``DistrictData.building_series``.
BUILDING_SERIES: tuple[str, ...] = (
    INDOOR_TEMPERATURE,
    UNMET_SETPOINT,
    INDOOR_HUMIDITY,
    NON_SHIFTABLE,
    DHW_LOAD,
    COOLING_LOAD,
    SOLAR_PER_KW,
)
#: Columns that are energies or powers and so may not be negative.
NON_NEGATIVE: frozenset[str] = frozenset({NON_SHIFTABLE, DHW_LOAD, COOLING_LOAD, SOLAR_PER_KW})
BUILDING_COLUMNS: tuple[str, ...] = TIME_COLUMNS + BUILDING_SERIES

OUTDOOR_TEMPERATURE = "Outdoor Drybulb Temperature [C]"
OUTDOOR_HUMIDITY = "Outdoor Relative Humidity [%]"
DIFFUSE_SOLAR = "Diffuse Solar Radiation [W/m2]"
DIRECT_SOLAR = "Direct Solar Radiation [W/m2]"
_WEATHER_BASE = (OUTDOOR_TEMPERATURE, OUTDOOR_HUMIDITY, DIFFUSE_SOLAR, DIRECT_SOLAR)
#: The 16 weather columns: the four actual values, then each one's 6, 12 and 24 h "predictions".
WEATHER_COLUMNS: tuple[str, ...] = _WEATHER_BASE + tuple(
    f"{lead}h Prediction {name}" for name in _WEATHER_BASE for lead in (6, 12, 24)
)
WEATHER_FILE = "weather.csv"
ATTRIBUTES_FILE = "attributes.json"
