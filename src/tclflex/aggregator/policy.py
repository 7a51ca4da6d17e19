"""The aggregator's policy theta = {omega, Phi} and its plan (the paper's Eqs. (1a)-(1c)).

For every hour k = 0..T-1 of the QP's horizon, at hour t:

    P~_{t+k} = sum_{l=-T..T} omega_l sum_i P^_{t+k+l}^(i)                     (1a)
    DeltaP_{t+k} = P~_{t+k} - sum_i P^_{t+k}^(i)                              (1b)
    DeltaP_{t+k}^(i) = Phi_i DeltaP_{t+k}                                     (1c)

P^ is each building's no-storage net demand: its forecast for hours >= t, and for past hours what it was
(metered net load minus what its storage shifted). Where a window reaches past the hours available (beyond
the forecasts, or before the start of the run) the filter is truncated to the available hours and rescaled by
sum(omega) / sum(available omega), so a full window is unchanged.

Parametrisation: theta is one flat vector, the 2T+1 taps omega followed by B free parameters phi with
Phi = softmax(phi), so Phi stays on the simplex under any perturbation. omega starts as the moving average
1 / (2T+1); Phi starts proportional to each building's positive no-storage net demand over the training
(odd) months.

Beyond the paper, a richer policy for the same evolution strategy (``hourly_gain``): 24 more parameters g, one
per hour of the day, scale the district's shift of each horizon hour by its hour of the day,
DeltaP_{t+k} <- (1 + g_{hour(t+k)}) DeltaP_{t+k}, so the ES can learn to shift harder at some hours of the day
than at others; g starts at 0 (the paper's policy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray, IntArray

HOURS_PER_DAY = 24


@dataclass(frozen=True)
class PolicyLayout:
    """Where omega and phi sit in theta, for a horizon T and B buildings."""

    horizon_h: int
    n_buildings: int
    hourly_gain: bool = False

    @property
    def n_taps(self) -> int:
        return 2 * self.horizon_h + 1

    @property
    def size(self) -> int:
        return self.n_taps + self.n_buildings + (HOURS_PER_DAY if self.hourly_gain else 0)

    def omega(self, theta: FloatArray) -> FloatArray:
        """(2T+1,) the filter taps, for l = -T..T."""
        return np.asarray(theta[: self.n_taps])

    def phi(self, theta: FloatArray) -> FloatArray:
        """(B,) the apportioning Phi = softmax(phi), on the simplex."""
        z = theta[self.n_taps : self.n_taps + self.n_buildings]
        w = np.exp(z - z.max())
        return np.asarray(w / w.sum())

    def gain(self, theta: FloatArray) -> FloatArray:
        """(24,) the shift's gain 1 + g per hour of the day (ones without ``hourly_gain``)."""
        if not self.hourly_gain:
            return np.ones(HOURS_PER_DAY)
        return np.asarray(1.0 + theta[self.n_taps + self.n_buildings :])


@dataclass(frozen=True, eq=False)
class ClassPolicyLayout:
    """theta = [omega (2T+1 taps), phi (C class log-weights) (, 24 hourly gains)] for a district of many buildings:
    Phi is parametrised per class of building, so the ES searches 2T+1 + C numbers whatever the buildings' count:

        Phi_i = w_c(i) s_i / sum_j w_c(j) s_j,   w_c = exp(phi_c)

    with s_i the building's positive no-storage net demand over the training months (phi = 0 gives the paper's
    initial Phi back).

    Attributes:
        horizon_h: T.
        classes: (B,) each building's class in 0..C-1.
        share_kwh: (B,) s_i.
        n_classes: C.
    """

    horizon_h: int
    classes: IntArray
    share_kwh: FloatArray
    n_classes: int
    hourly_gain: bool = False

    def __post_init__(self) -> None:
        if self.classes.shape != self.share_kwh.shape or self.classes.ndim != 1:
            raise ConfigError("classes and share_kwh must be (B,) arrays of the same length")
        if self.classes.size and (self.classes.min() < 0 or self.classes.max() >= self.n_classes):
            raise ConfigError(f"a building's class is out of 0..{self.n_classes - 1}")
        if not (self.share_kwh > 0).any():
            raise ConfigError("the district has no positive no-storage demand in the training months to apportion by")

    @property
    def n_buildings(self) -> int:
        return int(self.classes.shape[0])

    @property
    def n_taps(self) -> int:
        return 2 * self.horizon_h + 1

    @property
    def size(self) -> int:
        return self.n_taps + self.n_classes + (HOURS_PER_DAY if self.hourly_gain else 0)

    def initial_theta(self) -> FloatArray:
        """omega the moving average, phi = 0 (Phi proportional to the training shares), no gains."""
        gains = np.zeros(HOURS_PER_DAY if self.hourly_gain else 0)
        return np.concatenate([np.full(self.n_taps, 1.0 / self.n_taps), np.zeros(self.n_classes), gains])

    def omega(self, theta: FloatArray) -> FloatArray:
        return np.asarray(theta[: self.n_taps])

    def class_weight(self, theta: FloatArray) -> FloatArray:
        """(C,) w_c = exp(phi_c), scaled by exp(-max phi) (Phi does not change)."""
        z = theta[self.n_taps : self.n_taps + self.n_classes]
        return np.asarray(np.exp(z - z.max()))

    def phi(self, theta: FloatArray) -> FloatArray:
        """(B,) Phi_i = w_c(i) s_i / sum_j w_c(j) s_j."""
        weighted = self.class_weight(theta)[self.classes] * self.share_kwh
        return np.asarray(weighted / weighted.sum())

    def gain(self, theta: FloatArray) -> FloatArray:
        if not self.hourly_gain:
            return np.ones(HOURS_PER_DAY)
        return np.asarray(1.0 + theta[self.n_taps + self.n_classes :])


Layout = PolicyLayout | ClassPolicyLayout
"""Where the policy's numbers sit in theta: one free phi per building, or one per class of building."""


def initial_theta(layout: PolicyLayout, training_net_kwh: FloatArray) -> FloatArray:
    """omega a moving average; Phi proportional to each building's positive no-storage net demand.

    Args:
        training_net_kwh: (H, B) the buildings' no-storage net demand over the training (odd) months.
    """
    return initial_theta_from_share(layout, np.clip(np.asarray(training_net_kwh), 0, None).sum(axis=0))


def initial_theta_from_share(layout: PolicyLayout, share_kwh: FloatArray) -> FloatArray:
    """``initial_theta`` from (B,) each building's positive no-storage net demand summed over the training months."""
    share = np.asarray(share_kwh, dtype=np.float64)
    if share.shape != (layout.n_buildings,) or not (share > 0).all():
        raise ConfigError("every building needs some positive no-storage demand in the training months")
    omega = np.full(layout.n_taps, 1.0 / layout.n_taps)
    phi = np.log(share / share.sum())
    gains = np.zeros(HOURS_PER_DAY if layout.hourly_gain else 0)
    return np.concatenate([omega, phi - phi.mean(), gains])


def plan_shift(
    layout: Layout,
    theta: FloatArray,
    past_aggregate_kwh: FloatArray,
    forecast_aggregate_kwh: FloatArray,
    hour_of_day: int | None = None,
) -> FloatArray:
    """Eqs. (1a)-(1b): (T,) the district's shift over the horizon, with the layout's hourly gains if any.

    Args:
        past_aggregate_kwh: (T,) the district's no-storage net demand of hours t-T .. t-1 (NaN where not available).
        forecast_aggregate_kwh: (F,) its forecast for hours t .. t+F-1 (F >= T; NaN allowed).
        hour_of_day: the hour of the day of hour t (0..23), for the layout's ``hourly_gain``.
    """
    t_h = layout.horizon_h
    if forecast_aggregate_kwh.shape[0] < t_h or past_aggregate_kwh.shape[0] != t_h:
        raise ConfigError(f"need {t_h} past hours and at least {t_h} forecast hours")
    delta = district_shift(layout.omega(theta), past_aggregate_kwh, forecast_aggregate_kwh)
    if layout.hourly_gain:
        if hour_of_day is None:
            raise ConfigError("a policy with hourly gains needs the hour of the day")
        delta = delta * layout.gain(theta)[(hour_of_day + np.arange(t_h)) % HOURS_PER_DAY]
    return delta


def plan_requests(
    layout: Layout,
    theta: FloatArray,
    past_net_kwh: FloatArray,
    forecast_net_kwh: FloatArray,
    flexibility_kwh: FloatArray | None = None,
    hour_of_day: int | None = None,
) -> FloatArray:
    """Eqs. (1a)-(1c): (B, T) the shift DeltaP^(i) asked of each building over the horizon.

    Args:
        past_net_kwh: (B, T) no-storage net demand of hours t-T .. t-1 (NaN where not available).
        forecast_net_kwh: (B, F) forecast no-storage net demand of hours t .. t+F-1 (F >= T; NaN allowed).
        flexibility_kwh: (B, 2) beyond the paper: each building's electricity it can still add (column 0, by
            charging its tanks) and shed (column 1, by discharging them) now; a shift up is then apportioned by
            Phi_i up_i / sum(Phi up), a shift down by Phi_i down_i / sum(Phi down) (the paper's fixed Phi where
            a sum is 0). None: the paper's (1c).
        hour_of_day: the hour of the day of hour t (0..23), for the layout's ``hourly_gain``.
    """
    if past_net_kwh.ndim != 2 or forecast_net_kwh.ndim != 2:
        raise ConfigError("past and forecast net demand must be (B, hours) arrays")
    delta = plan_shift(layout, theta, past_net_kwh.sum(axis=0), forecast_net_kwh.sum(axis=0), hour_of_day)
    return apportion(layout.phi(theta), delta, flexibility_kwh)


def apportion(phi: FloatArray, delta_kwh: FloatArray, flexibility_kwh: FloatArray | None = None) -> FloatArray:
    """Eq. (1c): (B, T) the district's shift (T,) apportioned by Phi (B,), or, with ``flexibility_kwh`` (B, 2),
    by Phi weighted by what each building can still add (a shift up) or shed (a shift down), as
    ``plan_requests``."""
    if flexibility_kwh is None:
        return np.asarray(phi[:, None] * delta_kwh[None, :])  # (1c)
    shares = []
    for column in (0, 1):
        weighted = phi * np.clip(flexibility_kwh[:, column], 0.0, None)
        total_w = weighted.sum()
        shares.append(weighted / total_w if total_w > 0 else phi)
    share = np.where(delta_kwh[None, :] >= 0, shares[0][:, None], shares[1][:, None])  # (B, T)
    return np.asarray(share * delta_kwh[None, :])


def district_shift(omega: FloatArray, past_aggregate_kwh: FloatArray, forecast_aggregate_kwh: FloatArray) -> FloatArray:
    """Eqs. (1a)-(1b) on the aggregate: (T,) the district's shift DeltaP over the horizon.

    Args:
        omega: (2T+1,) the filter taps.
        past_aggregate_kwh: (T,) the district's no-storage net demand of hours t-T .. t-1 (NaN: not available).
        forecast_aggregate_kwh: (F,) its forecast for hours t .. t+F-1 (F >= T; NaN allowed).
    """
    n_taps = omega.shape[0]
    t_h = (n_taps - 1) // 2
    aggregate = np.concatenate([past_aggregate_kwh, forecast_aggregate_kwh])  # NaN propagates
    padded = np.full(t_h + n_taps - 1, np.nan)  # hours t-T .. t+2T-1
    m = min(padded.size, aggregate.size)
    padded[:m] = aggregate[:m]
    windows = np.lib.stride_tricks.sliding_window_view(padded, n_taps)[:t_h]  # (T, 2T+1)
    available = np.isfinite(windows)
    weights = np.where(available, omega[None, :], 0.0)
    total = omega.sum()
    denominator = weights.sum(axis=1)
    scale = np.divide(total, denominator, out=np.ones(t_h), where=np.abs(denominator) > 1e-12)
    target = (np.where(available, windows, 0.0) * weights).sum(axis=1) * scale  # (1a)
    return np.asarray(target - padded[t_h : 2 * t_h])  # (1b)
