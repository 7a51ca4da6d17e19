"""The forecasters of the closed loop by name: the ones computed from the data (``oracle``, ``persistence``,
``yesterday``) and the shipped learned models with the options after their name (``+gbm``, ``+yesterday``,
``+weekly``)."""

from __future__ import annotations

from tclflex.core.errors import ConfigError
from tclflex.data import DistrictData
from tclflex.forecast.base import FORECASTERS, WEEKLY_LAGS_H, Forecaster, LaggedBeyondHorizon, YesterdayBeyondHorizon
from tclflex.forecast.weights import SEQ2SEQ_MODELS

#: What a learned model's total-load forecast is averaged with: nothing, or the shipped boosted trees (``+gbm``,
#: ``forecast.boosted``, beyond the paper).
LEARNED_BLENDS: tuple[str, ...] = ("", "+gbm")


#: What fills the learned models' leads past 12 hours.
LEARNED_FILLERS: tuple[str, ...] = ("", "+yesterday", "+weekly")


#: Every forecaster name the closed loop accepts.
FORECASTER_NAMES: tuple[str, ...] = (
    *FORECASTERS,
    *(m + g + f for m in SEQ2SEQ_MODELS for g in LEARNED_BLENDS for f in LEARNED_FILLERS),
)


def make_forecaster(name: str, data: DistrictData, full_data: DistrictData | None = None) -> Forecaster:
    """A forecaster by name over the district's data; ``seq2seq`` (the shipped learned models) also needs the
    full data the district was taken from (the zone's year); ``seq2seq+yesterday`` is ``seq2seq`` with the net
    demand beyond its 12 hours from the day before (``YesterdayBeyondHorizon``); ``seq2seq+weekly`` with the mean
    of the same hour a day and a week before, looked up in the full data (beyond the paper). ``seq2seq-mape``
    and its ``+yesterday`` and ``+weekly`` are the same with the models fine-tuned on the MAPE. ``+gbm`` after
    the model's name (``seq2seq-mape+gbm+weekly``) averages its total-load forecast with the shipped boosted
    trees' (beyond the paper)."""
    if name not in FORECASTER_NAMES:
        raise ConfigError(f"forecaster must be one of {FORECASTER_NAMES}, got {name!r}")
    if name in FORECASTERS:
        return FORECASTERS[name](data)
    from tclflex.forecast.boosted import shipped_boosted_dir
    from tclflex.forecast.learned import Seq2SeqForecaster
    from tclflex.forecast.weights import shipped_weights_dir

    model, *options = name.split("+")
    filler = next((o for o in options if o != "gbm"), "")
    boosted = shipped_boosted_dir() if "gbm" in options else None
    full = full_data if full_data is not None else data
    learned = Seq2SeqForecaster(data, full, shipped_weights_dir(model), boosted_dir=boosted)
    if filler == "weekly":
        return LaggedBeyondHorizon(learned, data, full, WEEKLY_LAGS_H)
    return YesterdayBeyondHorizon(learned, data) if filler == "yesterday" else learned
