"""The forecasters of the closed loop: a registry of named models, and a forecaster as data (:class:`ForecasterSpec`,
a model, what its total load is blended with, what fills the leads past its horizon).

The models registered here: ``oracle``, ``persistence`` and ``yesterday`` (computed from the data), and the
shipped learned models ``seq2seq`` (the paper's loss) and ``seq2seq-mape`` (fine-tuned on the MAPE, beyond the
paper). A learned model may be blended with the shipped boosted trees (``gbm``), its district total at leads 1..12
corrected (``district``: ``forecast.correction``, fitted on the full data's training months), averaged with its
schedule forecast (``schedule``, the seq2seq models only: ``forecast.schedule``, the non-shiftable and hot-water
loads from the same hour one and two weeks before), that forecast's cooling corrected by boosted trees (``cooling``,
with ``schedule`` only: ``forecast.cooling``) and filled past its 12 hours (``yesterday``: the same
hour the day before; ``weekly``: the mean of the same hour a day and a week before, looked up in the full data). A
configuration names a forecaster by its spec's name, ``model[+gbm][+district][+schedule[+cooling]][+filler]``
(``seq2seq+district+schedule+cooling+weekly``). ``register_model`` adds a user's model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

from tclflex.core.errors import ConfigError
from tclflex.data import DistrictData
from tclflex.forecast.base import FORECASTERS, WEEKLY_LAGS_H, Forecaster, LaggedBeyondHorizon, YesterdayBeyondHorizon
from tclflex.forecast.weights import SEQ2SEQ_MODELS

Blend = Literal["", "gbm"]
Correction = Literal["", "district"]
Schedule = Literal["", "schedule"]
Cooling = Literal["", "cooling"]
Filler = Literal["", "yesterday", "weekly"]
BLENDS: tuple[str, ...] = get_args(Blend)
CORRECTIONS: tuple[str, ...] = get_args(Correction)
SCHEDULES: tuple[str, ...] = get_args(Schedule)
COOLINGS: tuple[str, ...] = get_args(Cooling)
FILLERS: tuple[str, ...] = get_args(Filler)

ModelFactory = Callable[[DistrictData, DistrictData, "ForecasterSpec"], Forecaster]
"""(the district's data, the full data it was taken from, the spec: its blend, its weights) -> the forecaster."""


@dataclass(frozen=True)
class _Model:
    factory: ModelFactory
    composable: bool  # takes a blend and a filler (the learned models, whose horizon is 12 hours)


_MODELS: dict[str, _Model] = {}


def register_model(name: str, factory: ModelFactory, *, composable: bool = False) -> None:
    """Register a forecasting model by name (``composable``: it may be blended and filled past its horizon)."""
    if not name or "+" in name:
        raise ConfigError(f"a model's name is a non-empty word without '+', got {name!r}")
    _MODELS[name] = _Model(factory, composable)


@dataclass(frozen=True)
class ForecasterSpec:
    """A forecaster as data.

    Attributes:
        model: a registered model (``model_names()``).
        blend: ``gbm``: the model's total-load forecast averaged with the shipped boosted trees' (beyond the paper).
        correction: ``district``: the district total at leads 1..12 corrected by ``forecast.correction`` (beyond
            the paper).
        filler: what fills the net demand and loads past the model's horizon: ``yesterday`` or ``weekly``.
        weights: a learned model's weights folder (``tclflex forecast train --out``); empty: the shipped ones.
        schedule: ``schedule``: the (corrected) forecast averaged with the model's schedule forecast
            (``forecast.schedule``; a seq2seq model only; beyond the paper).
        cooling: ``cooling``: the schedule forecast's cooling load corrected by boosted trees (``forecast.cooling``;
            with ``schedule`` only; beyond the paper).
    """

    model: str
    blend: Blend = ""
    filler: Filler = ""
    weights: str = ""
    correction: Correction = ""
    schedule: Schedule = ""
    cooling: Cooling = ""

    def __post_init__(self) -> None:
        if self.model not in _MODELS:
            raise ConfigError(f"forecasting model must be one of {', '.join(model_names())}; got {self.model!r}")
        options_known = self.blend in BLENDS and self.correction in CORRECTIONS and self.schedule in SCHEDULES
        if not options_known or self.cooling not in COOLINGS or self.filler not in FILLERS:
            raise ConfigError(f"forecaster {self.name!r}: blend must be one of {BLENDS}, correction one of "
                              f"{CORRECTIONS}, schedule one of {SCHEDULES}, cooling one of {COOLINGS}, filler one "
                              f"of {FILLERS}")  # fmt: skip
        if self.cooling and not self.schedule:
            raise ConfigError(f"forecaster {self.name!r}: +cooling corrects the schedule forecast's cooling: it "
                              "needs +schedule")  # fmt: skip
        options = self.blend or self.correction or self.schedule or self.filler or self.weights
        if options and not _MODELS[self.model].composable:
            raise ConfigError(f"forecaster {self.name!r}: {self.model} takes no blend, correction, schedule, filler "
                              "or weights")  # fmt: skip
        if self.schedule and self.model not in SEQ2SEQ_MODELS:
            raise ConfigError(f"forecaster {self.name!r}: only the seq2seq models ({', '.join(SEQ2SEQ_MODELS)}) "
                              "take a schedule")  # fmt: skip

    @property
    def name(self) -> str:
        """``model[+gbm][+district][+schedule[+cooling]][+filler]``, as a configuration names it."""
        parts = (self.model, self.blend, self.correction, self.schedule, self.cooling, self.filler)
        return "+".join(p for p in parts if p)

    @classmethod
    def parse(cls, name: str) -> ForecasterSpec:
        """The spec a name stands for (``seq2seq-mape+gbm+district+schedule+cooling+weekly``)."""
        model, *options = name.split("+")
        blend = "gbm" if "gbm" in options else ""
        correction = "district" if "district" in options else ""
        schedule = "schedule" if "schedule" in options else ""
        cooling = "cooling" if "cooling" in options else ""
        filler = next((o for o in options if o not in ("gbm", "district", "schedule", "cooling")), "")
        try:  # the spec's own checks refuse what no name may stand for
            named = {"correction": correction, "schedule": schedule, "cooling": cooling}
            spec: ForecasterSpec | None = cls(model, blend, filler, **named)  # type: ignore[arg-type]
        except ConfigError:
            spec = None
        if spec is None or spec.name != name:  # unknown, or options repeated or misordered
            raise ConfigError(f"forecaster must be {forecaster_grammar()}; got {name!r}")
        return spec


def model_names() -> tuple[str, ...]:
    """The registered models."""
    return tuple(_MODELS)


def forecaster_grammar() -> str:
    """How a forecaster's name is made, in one line (for a command's help): the plain models, and the learned
    ones with their options in order."""
    plain = [m for m, entry in _MODELS.items() if not entry.composable]
    learned = [m for m, entry in _MODELS.items() if entry.composable]
    options = [f"[+{b}]" for b in BLENDS if b] + [f"[+{c}]" for c in CORRECTIONS if c]
    options += [f"[+{s}[+{c}]]" for s in SCHEDULES if s for c in COOLINGS if c]
    fillers = "|".join(f"+{f}" for f in FILLERS if f)
    example = "seq2seq+district+schedule+cooling+weekly"
    return f"{', '.join(plain)}, or ({'|'.join(learned)}){''.join(options)}[{fillers}] (e.g. {example})"


def forecaster_names() -> tuple[str, ...]:
    """Every forecaster name the closed loop accepts (each model with each option and filler it takes)."""
    names: list[str] = []
    for model, entry in _MODELS.items():
        schedules = (
            [(s, c) for s in SCHEDULES for c in COOLINGS if s or not c] if model in SEQ2SEQ_MODELS else [("", "")]
        )
        grid = [(b, c, s, f) for b in BLENDS for c in CORRECTIONS for s in schedules for f in FILLERS]
        for b, c, (s, k), f in grid if entry.composable else [("", "", ("", ""), "")]:
            names.append(ForecasterSpec(model, b, f, correction=c, schedule=s, cooling=k).name)  # type: ignore[arg-type]
    return tuple(names)


def make_forecaster(
    spec: ForecasterSpec | str, data: DistrictData, full_data: DistrictData | None = None, *, weights: str = ""
) -> Forecaster:
    """The forecaster a spec (or its name) describes over the district's data; ``full_data`` is the data the
    district was taken from (the zone's year): the learned models' features and the ``weekly`` filler read it;
    ``weights`` (a learned model's weights folder) overrides the spec's."""
    spec = ForecasterSpec.parse(spec) if isinstance(spec, str) else spec
    if weights:
        spec = dataclasses.replace(spec, weights=weights)
    full = full_data if full_data is not None else data
    factory = _MODELS[spec.model].factory
    forecaster = factory(data, full, spec)
    if spec.correction == "district":
        from tclflex.forecast.correction import DistrictCorrected

        on_full = forecaster if data is full else factory(full, full, spec)
        forecaster = DistrictCorrected(forecaster, data, full, on_full, _training_months(spec))
    if spec.schedule == "schedule":
        from tclflex.forecast.schedule import MeanOf

        schedule = _learned_model(spec.model, schedule=True, cooling_trees=spec.cooling == "cooling")
        forecaster = MeanOf(forecaster, schedule(data, full, spec))
    if spec.filler == "weekly":
        return LaggedBeyondHorizon(forecaster, data, full, WEEKLY_LAGS_H)
    if spec.filler == "yesterday":
        return YesterdayBeyondHorizon(forecaster, data)
    return forecaster


def _weights_dir(spec: ForecasterSpec) -> Path:
    """A learned model's weights folder: the spec's, else the shipped one of its model."""
    from tclflex.forecast.weights import shipped_weights_dir

    return Path(spec.weights) if spec.weights else shipped_weights_dir(spec.model)


def _training_months(spec: ForecasterSpec) -> tuple[int, ...]:
    """The months a model was trained on: those its weights folder records for a learned model (the odd ones
    for the shipped weights), the odd ones for a user's."""
    from tclflex.forecast.features import ODD_MONTHS
    from tclflex.forecast.learned import training_months

    return training_months(_weights_dir(spec)) if spec.model in SEQ2SEQ_MODELS else ODD_MONTHS


def _data_model(name: str) -> ModelFactory:
    def factory(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
        return FORECASTERS[name](data)

    return factory


def _learned_model(name: str, *, schedule: bool = False, cooling_trees: bool = False) -> ModelFactory:
    """A seq2seq model's factory; ``schedule``: its schedule forecast (``forecast.schedule``), with
    ``cooling_trees`` its cooling corrected (``forecast.cooling``)."""

    def factory(data: DistrictData, full: DistrictData, spec: ForecasterSpec) -> Forecaster:
        from tclflex.forecast.boosted import shipped_boosted_dir
        from tclflex.forecast.learned import Seq2SeqForecaster

        boosted = shipped_boosted_dir() if spec.blend == "gbm" else None
        return Seq2SeqForecaster(
            data, full, _weights_dir(spec), boosted_dir=boosted, schedule=schedule, cooling_trees=cooling_trees
        )

    return factory


for _name in FORECASTERS:
    register_model(_name, _data_model(_name))
for _name in SEQ2SEQ_MODELS:
    register_model(_name, _learned_model(_name), composable=True)

#: The built-in forecaster names (``forecaster_names()`` adds those of models registered later).
FORECASTER_NAMES: tuple[str, ...] = forecaster_names()
