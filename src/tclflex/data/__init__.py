"""Datasets: the bundled 2020 climate zones and a user's own district folder."""

from __future__ import annotations

from tclflex.data.district_data import BuildingAttributes, DistrictData, data_fingerprint
from tclflex.data.loader import ZONES, load_folder, load_zone

__all__ = ["ZONES", "BuildingAttributes", "DistrictData", "data_fingerprint", "load_folder", "load_zone"]
