"""The heat pump's COP (the 2020 release's Carnot form) and its gradient, by hand and by finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from tclflex.core.physics import COP_LIMIT, KELVIN, carnot_cop, carnot_cop_gradient


def test_cop_by_hand_and_held_at_its_limit() -> None:
    t_out = np.array([30, 35.0, 8.0, 20.0, 8.0])  # the last: T_out = T_target, a division by zero
    cop = carnot_cop(t_out, 0.2, np.array([8.0, 8.0, 8.0, 30.0, 8]))
    assert cop.dtype == np.float64
    # 0.2 * 281.15 / 22; 0.2 * 281.15 / 27; then 0/0-like, negative and 1/0: all held at 20
    np.testing.assert_allclose(cop, [0.2 * (8 + KELVIN) / 22, 0.2 * (8 + KELVIN) / 27, COP_LIMIT, COP_LIMIT,
                                     COP_LIMIT], rtol=1e-14)  # fmt: skip
    assert carnot_cop(10.5, 0.2, 8.0) == pytest.approx(COP_LIMIT)  # 0.2 * 281.15 / 2.5 = 22.5 > 20
    assert carnot_cop(70.0, 0.2, 8.0) == pytest.approx(0.2 * (8 + KELVIN) / 62, rel=1e-14)  # below 1, not held


def test_gradient_matches_finite_differences_and_is_zero_where_held() -> None:
    rng = np.random.default_rng(0)
    t_out = np.concatenate([rng.uniform(15, 40, 45), [6.0, 8.5, 9.0, 9.5, 12.0]])  # the last five near T or below
    eta = rng.uniform(0.15, 0.3, 50)
    target = np.concatenate([rng.uniform(5, 10, 45), [8.0, 8.0, 8.0, 8.0, 8.0]])
    d_eta, d_target = carnot_cop_gradient(t_out, eta, target)
    h = 1e-6
    fd_eta = (carnot_cop(t_out, eta + h, target) - carnot_cop(t_out, eta - h, target)) / (2 * h)
    fd_target = (carnot_cop(t_out, eta, target + h) - carnot_cop(t_out, eta, target - h)) / (2 * h)
    free = carnot_cop(t_out, eta, target) < COP_LIMIT - 1e-3
    assert free.sum() > 30 and (~free).sum() > 0  # both kinds of points are tested
    np.testing.assert_allclose(d_eta[free], fd_eta[free], rtol=1e-6)
    np.testing.assert_allclose(d_target[free], fd_target[free], rtol=1e-5)
    np.testing.assert_array_equal(d_eta[~free], 0.0)
    np.testing.assert_array_equal(d_target[~free], 0.0)
    # by hand at one point: d/d eta = (T + K) / (T_out - T); d/dT = eta (T_out + K) / (T_out - T)^2
    g_eta, g_target = carnot_cop_gradient([30, 70], [0.2, 0.2], [8, 8])  # the second: a COP below 1, not held
    np.testing.assert_allclose(g_eta, [(8 + KELVIN) / 22, (8 + KELVIN) / 62], rtol=1e-14)
    np.testing.assert_allclose(g_target, [0.2 * (30 + KELVIN) / 22**2, 0.2 * (70 + KELVIN) / 62**2], rtol=1e-14)
