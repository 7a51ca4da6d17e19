"""Where the forecasters' weights are: the models shipped inside the package, and the layout of a weights folder
(one weight set, ``load.pt`` and ``solar.pt``, or an ensemble of ``member-*`` sets)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from tclflex.core.errors import ConfigError

#: The shipped learned models, by forecaster name, and their folder under ``forecast/weights/``.
SEQ2SEQ_MODELS: dict[str, str] = {"seq2seq": "", "seq2seq-mape": "mape"}


def shipped_weights_dir(model: str = "seq2seq") -> Path:
    """The folder of a model's weights shipped inside the package: ``seq2seq`` (trained on the MSE, the paper's
    loss) or ``seq2seq-mape`` (the same fine-tuned on the MAPE, beyond the paper)."""
    if model not in SEQ2SEQ_MODELS:
        raise ConfigError(f"learned forecaster must be one of {tuple(SEQ2SEQ_MODELS)}, got {model!r}")
    root = Path(str(resources.files("tclflex.forecast").joinpath("weights")))
    return root / SEQ2SEQ_MODELS[model] if SEQ2SEQ_MODELS[model] else root


MEMBER_PREFIX = "member-"


def weight_sets(folder: Path) -> list[Path]:
    """The weight sets (folders with load.pt and solar.pt) of a model folder: the folder itself, or for an
    ensemble its ``member-*`` subfolders in order; an error that names what to run if it holds neither."""
    if (folder / "load.pt").is_file():
        return [folder]
    members = sorted(p for p in folder.glob(f"{MEMBER_PREFIX}*") if (p / "load.pt").is_file())
    if not members:
        raise ConfigError(f"{folder / 'load.pt'}: no forecaster weights; run `tclflex forecast train` to make them")
    return members


def one_weight_set(folder: Path) -> Path:
    """``folder`` if it is one weight set (what training can start from); an error naming its members if it is an
    ensemble, and the error of :func:`weight_sets` if it holds no weights."""
    sets = weight_sets(folder)
    if sets != [folder]:
        names = ", ".join(p.name for p in sets)
        raise ConfigError(f"{folder} is an ensemble ({names}); training starts from one weight set: pass one of them")
    return folder


def weight_files(folder: Path) -> list[Path]:
    """Every load.pt and solar.pt of a model folder's weight sets (what a cache of its forecasts is keyed on)."""
    return [s / name for s in weight_sets(folder) for name in ("load.pt", "solar.pt")]
