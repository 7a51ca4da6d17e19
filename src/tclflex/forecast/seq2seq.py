"""The paper's sequence-to-sequence GRU forecasters with attention (Section III-B), in PyTorch.

* :class:`LoadModel`: a weather encoder (GRU over the look-back's actual weather followed by the horizon's
  forecast weather, time features appended) and a building-state encoder (GRU over the look-back's building
  states with the static attributes and time features); a GRU decoder with two attention modules, one per
  encoder, producing the H hours autoregressively (each step's output is the next step's input; each step also reads the
  weather and the targets of the same hour one day and one week before, all in the past).
* :class:`SolarModel`: a GRU encoder over the weather only and a GRU decoder with one attention module.

Attention is bilinear, after Bahdanau: score_j = (W_q h) . (W_k e_j) with ``attention`` hidden units, softmax
over the encoder steps, the context the weighted sum of the encoder states. Every GRU is a :class:`DropoutGRUCell`
stepped in Python so that recurrent dropout applies to the hidden state (one mask per sequence, on the state's
recurrent products, as the paper's Keras GRUs do; ``torch.nn.GRU`` does not apply dropout inside a one-layer
GRU). Inputs and targets are standardised by
statistics of the training windows (``Normaliser``), targets per building.

torch is imported only here (``pip install 'tclflex[forecast]'``).
"""

from __future__ import annotations

from dataclasses import dataclass

from tclflex.core.errors import ConfigError
from tclflex.forecast.targets import LOSSES

try:
    import torch
    from torch import nn
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("the seq2seq forecasters need PyTorch: pip install 'tclflex[forecast]'") from exc


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and training hyper-parameters (the paper's defaults).

    Attributes:
        hidden: GRU hidden units (the paper: 128 for the load model, 32 for the solar model).
        attention: hidden units of each attention module (128).
        recurrent_dropout: dropout on the GRUs' hidden state (0.75 load, 0.5 solar).
        lookback_h: hours of past data the encoders read (24).
        horizon_h: hours predicted (12).
        learning_rate: Adam's (1e-3).
        teacher_forcing: probability of feeding the true previous value to the decoder in training (0.5).
        batch_size: 64.
        max_epochs: 50.
        patience: epochs without a validation gain before stopping (2).
        loss: what training minimises and early-stops on: ``"mse"``, the paper's (mean squared error of the
            standardised targets), or ``"mape"`` (beyond the paper: the mean absolute percentage error over the
            target hours whose actual exceeds 5 % of that series' maximum over the training months, the score of
            Table II; its forecasts lean low, to the conditional median and below).
        target_weights: the loss's weight of each target (the load model: total load, cooling, hot water), for
            training and early stopping alike; empty = all 1 (the paper's). Beyond the paper: ``(1, 0, 0)``
            trains on the total load alone.
    """

    hidden: int = 128
    attention: int = 128
    recurrent_dropout: float = 0.75
    lookback_h: int = 24
    horizon_h: int = 12
    learning_rate: float = 1e-3
    teacher_forcing: float = 0.5
    batch_size: int = 64
    max_epochs: int = 50
    patience: int = 2
    loss: str = "mse"
    target_weights: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ConfigError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        weights = tuple(float(w) for w in self.target_weights)  # a list when read back from a weights file
        if any(not w >= 0 for w in weights) or (weights and not any(weights)):
            raise ConfigError(f"target_weights must be >= 0 and not all 0, got {self.target_weights!r}")
        object.__setattr__(self, "target_weights", weights)


class BilinearAttention(nn.Module):
    """score_j = (W_q h) . (W_k e_j); returns the context sum_j softmax(score)_j e_j."""

    def __init__(self, query: int, key: int, hidden: int) -> None:
        super().__init__()
        self.q = nn.Linear(query, hidden, bias=False)
        self.k = nn.Linear(key, hidden, bias=False)

    def forward(self, h: torch.Tensor, keys: torch.Tensor, projected: torch.Tensor | None = None) -> torch.Tensor:
        proj = self.k(keys) if projected is None else projected  # (N, S, A)
        scores = torch.einsum("na,nsa->ns", self.q(h), proj)
        weights = torch.softmax(scores, dim=1)
        return torch.einsum("ns,nsk->nk", weights, keys)


class DropoutGRUCell(nn.Module):
    """A GRU cell whose recurrent dropout masks the hidden state where it enters the recurrent products only
    (as Keras's ``recurrent_dropout``, after Gal and Ghahramani), never the carried state itself: masking the
    carry would scale the state by 1 / (1 - p) at every step and make it explode."""

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.input_map = nn.Linear(input_size, 3 * hidden_size)
        self.hidden_map = nn.Linear(hidden_size, 3 * hidden_size)

    def step(self, x_proj: torch.Tensor, h: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        """One step from the input's projection (N, 3H) and the state (N, H)."""
        hr, hz, hn = self.hidden_map(h if mask is None else h * mask).chunk(3, dim=1)
        xr, xz, xn = x_proj.chunk(3, dim=1)
        r = torch.sigmoid(xr + hr)
        z = torch.sigmoid(xz + hz)
        n = torch.tanh(xn + r * hn)
        return (1 - z) * n + z * h


def _mask(batch: int, hidden: int, p: float, training: bool, like: torch.Tensor) -> torch.Tensor | None:
    """One recurrent-dropout mask per sequence (inverted scaling), or None outside training."""
    if not training or p <= 0:
        return None
    keep = torch.empty(batch, hidden, dtype=like.dtype, device=like.device).bernoulli_(1 - p)
    return keep / (1 - p)


def _encode(cell: DropoutGRUCell, x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Run the cell over (N, S, F) with one recurrent-dropout mask; (N, S, hidden) states."""
    n, s, _ = x.shape
    projected = cell.input_map(x)  # all steps' input products at once
    h = x.new_zeros(n, cell.hidden_size)
    mask = _mask(n, cell.hidden_size, p, training, x)
    states = []
    for j in range(s):
        h = cell.step(projected[:, j], h, mask)
        states.append(h)
    return torch.stack(states, dim=1)


class LoadModel(nn.Module):
    """Total load, cooling load and hot-water load over the horizon (3 outputs)."""

    def __init__(
        self, weather_features: int, building_features: int, n_targets: int, config: ModelConfig, lag_features: int
    ) -> None:
        super().__init__()
        self.config = config
        h = config.hidden
        self.weather_cell = DropoutGRUCell(weather_features, h)
        self.building_cell = DropoutGRUCell(building_features, h)
        self.decoder_cell = DropoutGRUCell(n_targets + weather_features + lag_features, h)
        self.init = nn.Linear(2 * h, h)
        self.attend_weather = BilinearAttention(h, h, config.attention)
        self.attend_building = BilinearAttention(h, h, config.attention)
        self.out = nn.Linear(3 * h, n_targets)

    def forward(
        self,
        weather_past: torch.Tensor,
        weather_future: torch.Tensor,
        building: torch.Tensor,
        last: torch.Tensor,
        lags: torch.Tensor,
        targets: torch.Tensor | None = None,
        teacher_forcing: float = 0.0,
    ) -> torch.Tensor:
        p = self.config.recurrent_dropout
        weather = torch.cat([weather_past, weather_future], dim=1)
        enc_w = _encode(self.weather_cell, weather, p, self.training)
        enc_b = _encode(self.building_cell, building, p, self.training)
        proj_w = self.attend_weather.k(enc_w)
        proj_b = self.attend_building.k(enc_b)
        h = torch.tanh(self.init(torch.cat([enc_w[:, -1], enc_b[:, -1]], dim=1)))
        mask = _mask(h.shape[0], h.shape[1], p, self.training, h)
        prev = last
        outputs = []
        for j in range(weather_future.shape[1]):
            step_input = self.decoder_cell.input_map(torch.cat([prev, weather_future[:, j], lags[:, j]], dim=1))
            h = self.decoder_cell.step(step_input, h, mask)
            ctx_w = self.attend_weather(h, enc_w, proj_w)
            ctx_b = self.attend_building(h, enc_b, proj_b)
            y = self.out(torch.cat([h, ctx_w, ctx_b], dim=1))
            outputs.append(y)
            use_truth = targets is not None and self.training and torch.rand(()) < teacher_forcing
            prev = targets[:, j] if use_truth and targets is not None else y
        return torch.stack(outputs, dim=1)


class SolarModel(nn.Module):
    """Generation per kW over the horizon, from the weather only."""

    def __init__(self, weather_features: int, config: ModelConfig, lag_features: int) -> None:
        super().__init__()
        self.config = config
        h = config.hidden
        self.encoder_cell = DropoutGRUCell(weather_features, h)
        self.decoder_cell = DropoutGRUCell(1 + weather_features + lag_features, h)
        self.attend = BilinearAttention(h, h, config.attention)
        self.out = nn.Linear(2 * h, 1)

    def forward(
        self,
        weather_past: torch.Tensor,
        weather_future: torch.Tensor,
        building: torch.Tensor,
        last: torch.Tensor,
        lags: torch.Tensor,
        targets: torch.Tensor | None = None,
        teacher_forcing: float = 0.0,
    ) -> torch.Tensor:
        del building  # weather only
        p = self.config.recurrent_dropout
        enc = _encode(self.encoder_cell, torch.cat([weather_past, weather_future], dim=1), p, self.training)
        proj = self.attend.k(enc)
        h = enc[:, -1]
        mask = _mask(h.shape[0], h.shape[1], p, self.training, h)
        prev = last
        outputs = []
        for j in range(weather_future.shape[1]):
            step_input = self.decoder_cell.input_map(torch.cat([prev, weather_future[:, j], lags[:, j]], dim=1))
            h = self.decoder_cell.step(step_input, h, mask)
            y = self.out(torch.cat([h, self.attend(h, enc, proj)], dim=1))
            outputs.append(y)
            use_truth = targets is not None and self.training and torch.rand(()) < teacher_forcing
            prev = targets[:, j] if use_truth and targets is not None else y
        return torch.stack(outputs, dim=1)
