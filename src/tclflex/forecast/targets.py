"""What the forecasters predict and how they are scored: Table II's four targets, the training losses, the MAPE's
floor, and the day of the month that splits training from validation."""

from __future__ import annotations

import numpy as np

from tclflex.core.types import IntArray
from tclflex.data import DistrictData
from tclflex.forecast.features import LOAD_TARGETS, SOLAR_TARGET

TARGET_NAMES: tuple[str, ...] = (*LOAD_TARGETS, SOLAR_TARGET)


LOSSES: tuple[str, ...] = ("mse", "mape")  # what training can minimise (``seq2seq.ModelConfig.loss``)


MAPE_FLOOR = 0.05  # hours whose actual value is below 5 % of the series' maximum are not scored by MAPE


def model_name(loss: str) -> str:
    """Table II's (and the forecasters') name of a learned model trained on ``loss``: seq2seq, seq2seq-mape."""
    return "seq2seq" if loss == "mse" else f"seq2seq-{loss}"


def day_of_month(data: DistrictData) -> IntArray:
    """(H,) the day of the month (1..31) of every hour."""
    first = np.concatenate([[True], data.month[1:] != data.month[:-1]])
    start_of_month = np.maximum.accumulate(np.where(first, np.arange(data.n_hours), 0))
    return np.asarray((np.arange(data.n_hours) - start_of_month) // 24 + 1)
