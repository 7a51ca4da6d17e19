"""The Gymnasium environments: spaces as in the release, check_env, the reward, episodes equal the core."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tclflex.baselines import rbc_actions
from tclflex.core.errors import ActionsError, ConfigError
from tclflex.sim import District, simulate
from tclflex.sim.env import OBSERVATION_NAMES, CentralEnv, DecentralisedEnv, reward_2020


@pytest.mark.parametrize("cls", [DecentralisedEnv, CentralEnv])
def test_check_env(zone1: District, cls: type) -> None:
    env = cls(zone1, slice(100, 148))
    with warnings.catch_warnings():
        # the release's observation bounds are equal for constant states (no PV: solar_gen is 0 .. 0)
        warnings.filterwarnings("ignore", message=".*maximum and minimum values are equal.*")
        warnings.filterwarnings("ignore", message=".*environment not having a spec.*")
        check_env(env, skip_render_check=True)


def test_spaces_as_in_the_release(zone1: District) -> None:
    dec = DecentralisedEnv(zone1)
    assert [sp.shape[0] for sp in dec.action_space] == [2, 2, 1, 1, 2, 2, 2, 2, 2]
    assert all(sp.dtype == np.float32 for sp in dec.action_space)
    np.testing.assert_allclose(dec.action_space[0].high, [1 / 3, 1 / 3], rtol=1e-7)
    assert len(dec.observation_space) == 9
    assert all(sp.shape == (len(OBSERVATION_NAMES),) == (27,) for sp in dec.observation_space)
    cen = CentralEnv(zone1)
    assert cen.action_space.shape == (16,)
    assert cen.observation_space.shape == (20 + 7 * 9,)


def _hours_actions(obs: tuple[np.ndarray, ...], env: DecentralisedEnv) -> list[np.ndarray]:
    hour = obs[0][OBSERVATION_NAMES.index("hour")]
    value = -0.08 if 9 <= hour <= 21 else 0.091
    return [np.full(sp.shape, value, dtype=np.float64) for sp in env.action_space]


def test_rbc_episode_through_env_equals_core(zone1: District) -> None:
    hours = slice(2000, 2200)
    env = DecentralisedEnv(zone1, hours)
    obs, info = env.reset(seed=1)
    assert info["hour"] == 2000
    nets, done = [], False
    while not done:
        obs, reward, done, truncated, info = env.step(_hours_actions(obs, env))
        assert not truncated
        nets.append(info["district_net_kwh"])
        assert reward == pytest.approx(float(reward_2020(info["building_net_kwh"]).sum()))
    core = simulate(zone1, rbc_actions(zone1.data.hour[hours], 9), start=2000).district_net_kwh[0]
    np.testing.assert_array_equal(np.array(nets), core)
    assert info["cost"].score == pytest.approx(100.0, abs=1e-12)  # the RBC normalised by itself
    with pytest.raises(ActionsError, match="reset"):
        env.step(_hours_actions(obs, env))


def test_central_env_same_dynamics(zone1: District) -> None:
    rng = np.random.default_rng(2)
    dec, cen = DecentralisedEnv(zone1, slice(0, 30)), CentralEnv(zone1, slice(0, 30))
    dec.reset(seed=0)
    cen.reset(seed=0)
    for _ in range(30):
        flat = rng.uniform(-0.3, 0.3, size=16)
        split = np.split(flat, np.cumsum([sp.shape[0] for sp in dec.action_space])[:-1])
        o1, r1, _, _, i1 = dec.step(split)
        o2, r2, _, _, i2 = cen.step(flat)
        assert r1 == r2
        assert i1["district_net_kwh"] == i2["district_net_kwh"]
        # the central observation holds the shared states once, then each building's 7
        np.testing.assert_array_equal(o2[:20], o1[0][:20])
        np.testing.assert_array_equal(o2[20:27], o1[0][20:])
        np.testing.assert_array_equal(o2[-7:], o1[8][20:])


def test_observation_soc_and_reset(zone1: District) -> None:
    env = DecentralisedEnv(zone1, slice(0, 10))
    obs, _ = env.reset(seed=3)
    assert obs[0][-2:].tolist() == [0.0, 0.0]
    obs, *_ = env.step([np.full(sp.shape, 0.1) for sp in env.action_space])
    assert 0 < obs[0][-2] <= 1  # the cooling tank was charged
    assert obs[2][-1] == 0.0  # building 3 has no hot-water tank
    first, _ = env.reset(seed=3)
    assert first[0][-2] == 0.0


def test_reward_2020_by_hand() -> None:
    e = np.array([10.0, -4.0, 2.0])  # sum 8 -> price 0.08
    np.testing.assert_allclose(reward_2020(e), [-0.8, 0.0, -0.16])
    np.testing.assert_allclose(reward_2020(np.array([-5.0, 1.0])), [0.0, 0.0])  # price 0 when net negative


def test_bad_actions_and_hours(zone1: District) -> None:
    env = DecentralisedEnv(zone1, slice(0, 5))
    env.reset()
    with pytest.raises(ActionsError, match="building 3"):
        env.step([np.zeros(2)] * 9)
    with pytest.raises(ActionsError, match="finite"):
        CentralEnv(zone1, slice(0, 5)).step(np.full(16, np.nan))
    with pytest.raises(ConfigError):
        DecentralisedEnv(zone1, slice(5, 6))


def test_same_seed_same_trajectory(zone1: District) -> None:
    def episode(seed: int) -> list[float]:
        env = CentralEnv(zone1, slice(500, 560))
        env.reset(seed=seed)
        env.action_space.seed(seed)
        nets, done = [], False
        while not done:
            _, _, done, _, info = env.step(env.action_space.sample())
            nets.append(info["district_net_kwh"])
        return nets

    assert episode(4) == episode(4)
    assert episode(4) != episode(5)
