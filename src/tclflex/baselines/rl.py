"""Model-free baselines: TD3 with one agent per building (the 2020 release's example) and a central PPO agent.

Both learn online during the evaluated pass(es) on the project's Gymnasium environments, with the 2020
release's reward, and are scored on the pass by the environment's ``info["cost"]`` (the code of
``tclflex evaluate``). stable-baselines3 is imported lazily (``pip install 'tclflex[rl]'``).

Observation scaling: each observation entry is mapped from its space's bounds to [-1, 1],
2 (x - low) / (high - low) - 1, and entries whose bounds are equal (constant states) to 0.

TD3: nine independent stable-baselines3 TD3 learners stepped in lockstep: each one sees its own building's
observation and reward (``info["building_rewards"]``), acts with Gaussian exploration noise (uniform random
actions for the first ``learning_starts`` steps), stores its transitions in its own replay buffer and takes
``gradient_steps`` updates every step. PPO: one stable-baselines3 PPO policy over the central environment, its
actions rescaled from [-1, 1] to the declared bounds (as stable-baselines3 recommends for Gaussian policies).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from tclflex.core.config import from_dict
from tclflex.core.errors import ConfigError
from tclflex.core.types import FloatArray
from tclflex.sim import District
from tclflex.sim.env import CentralEnv, DecentralisedEnv
from tclflex.sim.evaluate import Evaluation

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyper-parameters (stable-baselines3 names); small networks, as the 2020 release's example used.

    Attributes:
        learning_rate: Adam's, for the actor and the critics.
        buffer_size: replay buffer transitions per agent.
        learning_starts: steps of uniform random actions before learning.
        batch_size: transitions per gradient step.
        gradient_steps: updates per environment step.
        gamma: discount factor.
        exploration_noise: standard deviation of the Gaussian action noise, in the scaled action space [-1, 1].
        net_arch: hidden layers of the actor and the critics.
    """

    learning_rate: float = 1e-3
    buffer_size: int = 100_000
    learning_starts: int = 100
    batch_size: int = 128
    gradient_steps: int = 1
    gamma: float = 0.99
    exploration_noise: float = 0.1
    net_arch: tuple[int, ...] = (64, 64)


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (stable-baselines3 names and defaults, smaller networks).

    Attributes:
        learning_rate, n_steps, batch_size, n_epochs, gamma: as in stable-baselines3.
        net_arch: hidden layers of the policy and the value function.
        log_std_init: the Gaussian policy's initial log standard deviation in the rescaled action space [-1, 1]
            (stable-baselines3's default 0 makes the first policy nearly bang-bang between the bounds).
    """

    learning_rate: float = 3e-4
    n_steps: int = 2048
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    net_arch: tuple[int, ...] = (64, 64)
    log_std_init: float = -1.0


@dataclass(frozen=True)
class RLConfig:
    """A model-free baseline run.

    Attributes:
        passes: passes over the evaluation period; the score is the last pass's (the paper: 1).
        td3: TD3's hyper-parameters; ppo: PPO's.
    """

    passes: int = 1
    td3: TD3Config = field(default_factory=TD3Config)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def rl_config_from_dict(values: dict[str, Any]) -> RLConfig:
    """An RLConfig from nested plain values (unknown keys and wrong types are errors; ``core.config``)."""
    config = from_dict(RLConfig, values)
    if config.passes < 1:
        raise ConfigError(f"passes must be at least 1, got {config.passes}")
    return config


def _sb3() -> Any:
    try:
        import stable_baselines3
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ConfigError("the RL baselines need stable-baselines3: pip install 'tclflex[rl]'") from exc
    return stable_baselines3


class ObservationScaler:
    """Maps a Box's bounds to [-1, 1] (constant entries to 0)."""

    def __init__(self, low: NDArray[Any], high: NDArray[Any]) -> None:
        self.low = low.astype(np.float64)
        span = high.astype(np.float64) - self.low
        self.span = np.where(span > 0, span, 1.0)
        self.constant = span <= 0

    def __call__(self, obs: Any) -> NDArray[np.float32]:
        x = 2 * (np.asarray(obs, dtype=np.float64) - self.low) / self.span - 1
        return np.where(self.constant, 0.0, x).astype(np.float32)


@dataclass(frozen=True)
class RLRun:
    """The score of the last pass, every pass's score, the last pass's tank actions (N, B, 2), the seconds."""

    evaluation: Evaluation
    pass_scores: list[float]
    seconds: float
    actions: FloatArray


def _torch_threads() -> None:
    import torch

    torch.set_num_threads(1)


def run_td3(district: District, hours: slice, config: RLConfig, seed: int, progress: Progress | None = None) -> RLRun:
    """Nine TD3 agents learning online in lockstep over ``passes`` passes of ``hours``."""
    sb3 = _sb3()
    import gymnasium as gym
    from stable_baselines3.common.logger import Logger

    _torch_threads()
    env = DecentralisedEnv(district, hours)
    cfg = config.td3
    rng = np.random.default_rng(seed)
    obs_spaces = cast(list[spaces.Box], list(cast("spaces.Tuple[Any]", env.observation_space).spaces))
    act_spaces = cast(list[spaces.Box], list(cast("spaces.Tuple[Any]", env.action_space).spaces))
    scalers = [ObservationScaler(sp.low, sp.high) for sp in obs_spaces]
    agents = []
    for i, act_space in enumerate(act_spaces):

        class _Spaces(gym.Env[Any, Any]):
            observation_space = spaces.Box(-1.0, 1.0, obs_spaces[i].shape, dtype=np.float32)
            action_space = act_space

        agent = sb3.TD3(
            "MlpPolicy",
            _Spaces(),
            learning_rate=cfg.learning_rate,
            buffer_size=cfg.buffer_size,
            learning_starts=cfg.learning_starts,
            batch_size=cfg.batch_size,
            gamma=cfg.gamma,
            policy_kwargs={"net_arch": list(cfg.net_arch)},
            seed=seed * 100 + i,
            device="cpu",
        )
        agent.set_logger(Logger(folder=None, output_formats=[]))  # no SB3-* folder in the temp dir
        agents.append(agent)
    import torch

    n = hours.stop - hours.start
    scores, t0, evaluation = [], time.perf_counter(), None
    step = 0
    for _ in range(config.passes):
        obs, _ = env.reset(seed=seed)
        obs = [sc(o) for sc, o in zip(scalers, obs, strict=True)]
        done = False
        while not done:
            scaled_actions = []
            for agent, o in zip(agents, obs, strict=True):
                dim = agent.action_space.shape[0]
                if step < cfg.learning_starts:
                    a = rng.uniform(-1, 1, dim)
                else:
                    with torch.no_grad():
                        a = agent.actor(torch.as_tensor(o[None])).numpy()[0]
                    a = np.clip(a + rng.normal(0, cfg.exploration_noise, dim), -1, 1)
                scaled_actions.append(a.astype(np.float32))
            actions = [agent.policy.unscale_action(a) for agent, a in zip(agents, scaled_actions, strict=True)]
            next_obs, _, done, _, info = env.step(actions)
            next_obs = [sc(o) for sc, o in zip(scalers, next_obs, strict=True)]
            rewards = info["building_rewards"]
            for i, agent in enumerate(agents):
                agent.replay_buffer.add(
                    obs[i][None], next_obs[i][None], scaled_actions[i][None], np.array([rewards[i]]),
                    np.array([done]), [{}],
                )  # fmt: skip
                if step >= cfg.learning_starts:
                    agent.train(gradient_steps=cfg.gradient_steps, batch_size=cfg.batch_size)
            obs = next_obs
            step += 1
            if progress is not None and step % 500 == 0:
                progress(step, n * config.passes)
        evaluation = info["cost"]
        scores.append(evaluation.score)
    assert evaluation is not None
    return RLRun(evaluation, scores, time.perf_counter() - t0, env.episode_actions)


def run_ppo(district: District, hours: slice, config: RLConfig, seed: int, progress: Progress | None = None) -> RLRun:
    """One central PPO agent learning online over ``passes`` passes of ``hours``."""
    sb3 = _sb3()
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    _torch_threads()
    base = CentralEnv(district, hours)
    box = cast(spaces.Box, base.observation_space)
    scaler = ObservationScaler(box.low, box.high)
    costs: list[Evaluation] = []
    pass_actions: list[FloatArray] = []

    bound = cast(spaces.Box, base.action_space).high.astype(np.float64)

    class Scaled(gym.Wrapper[Any, Any, Any, Any]):
        """Observations to [-1, 1] by their bounds; actions from [-1, 1] to the declared bounds."""

        def __init__(self, env: CentralEnv) -> None:
            super().__init__(env)
            self.observation_space = spaces.Box(-1.0, 1.0, env.observation_space.shape, dtype=np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, env.action_space.shape, dtype=np.float32)

        def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
            obs, info = self.env.reset(**kwargs)
            return scaler(obs), info

        def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
            scaled = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * bound
            obs, reward, terminated, truncated, info = self.env.step(scaled)
            if terminated:
                costs.append(info["cost"])
                pass_actions.append(base.episode_actions)
            return scaler(obs), reward, terminated, truncated, info

    n = hours.stop - hours.start
    total = n * config.passes

    class Report(BaseCallback):
        def _on_step(self) -> bool:
            if progress is not None and self.num_timesteps % 500 == 0:
                progress(self.num_timesteps, total)
            return len(costs) < config.passes

    cfg = config.ppo
    model = sb3.PPO(
        "MlpPolicy",
        Scaled(base),
        learning_rate=cfg.learning_rate,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        gamma=cfg.gamma,
        policy_kwargs={"net_arch": list(cfg.net_arch), "log_std_init": cfg.log_std_init},
        seed=seed,
        device="cpu",
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3-* folder in the temp dir
    t0 = time.perf_counter()
    model.learn(total_timesteps=total + cfg.n_steps, callback=Report())
    if len(costs) < config.passes:
        raise RuntimeError("PPO stopped before the last pass ended")
    last = config.passes - 1
    scores = [c.score for c in costs[: config.passes]]
    return RLRun(costs[last], scores, time.perf_counter() - t0, pass_actions[last])


RUNNERS: dict[str, Callable[..., RLRun]] = {"td3": run_td3, "ppo": run_ppo}
