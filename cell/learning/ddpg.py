"""Seed 004's learned compensation: DDPG in numpy (Lillicrap et al. 2016; seed sec. 2).

- State s = (X, Y, Z, η): the step's ideal position (the path's vertex, m) and the payload
  the controller declares (kg), normalised to the training path.
- Action a = (ΔX, ΔY, ΔZ): the correction added to the vertex to make the motion command,
  bounded by ``max_action_m`` (tanh output).
- Reward r = σ·D_M(P_S, P_L), D_M = √((P_S − P_L)ᵀ·Σ⁻¹·(P_S − P_L)) (eqs. 8-9): P_S the
  measured position, P_L the ideal one, Σ the covariance of the measurement P_S (the
  tracker's, σ_t²·I unless given), σ < 0 set to −1 / mean D_M of the first episode. (The
  covariance of P_S − P_L over a pass was tried first: along a path the robot's error is
  nearly constant in some direction, Σ is then nearly singular there and the critic cannot
  fit a reward that steep.)
- Episodes: one pass along the path (the seed's circumscribed polygon), n steps each: the
  first without actions (the reward's scale), then ``random_episodes`` of random actions
  for the critic alone, then the actor's, with exploration noise.
  The next state is the next vertex, whatever the action did: the action cannot steer
  where the path goes next, so the discount γ defaults to 0 (the critic then learns the
  reward itself); it is a parameter, and the target networks are kept for γ > 0.
- Actor μ(s|θ) and critic Q(s, a|ω): two hidden tanh layers; replay buffer, target
  networks with soft updates τ, Gaussian exploration decaying per episode, Adam.

Everything is seeded: the same environment and seed give the same policy, bit for bit.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

__all__ = ["DDPGConfig", "DDPGPolicy", "PathEnvironment", "TrainingHistory", "train_ddpg"]

Array = NDArray[np.float64]


class PathEnvironment(Protocol):
    """One episode along a path in a cell: the states, then one action per step."""

    def begin(self, episode: int) -> Array:
        """Start an episode; its states (n, 4): each step's ideal position (m) and payload (kg)."""
        ...

    def act(self, step: int, action_m: Array) -> Array:
        """Command step ``step``'s position plus ``action_m``; the measured position P_S (m)."""
        ...


@dataclass(frozen=True)
class DDPGConfig:
    hidden: int = 64
    gamma: float = 0.0
    tau: float = 0.01
    actor_lr: float = 1e-3
    critic_lr: float = 2e-3
    batch: int = 128
    updates_per_step: int = 8
    buffer: int = 20_000
    max_action_m: float = 4e-3
    random_episodes: int = 2
    """After the first (no action), episodes of uniform random actions that train the
    critic alone (as TD3's start steps, Fujimoto et al. 2018): an actor that follows an
    untrained critic runs to its bounds first."""
    noise_m: float = 0.3e-3
    noise_decay: float = 0.93
    noise_floor_m: float = 0.01e-3
    tracker_sigma_m: float = 5e-6
    covariance_m2: tuple[tuple[float, ...], ...] | None = None
    """Σ of eq. 8 (m²); None: the tracker's, σ²·I."""


# -- a small network and its optimiser ------------------------------------------------------
class MLP:
    """Fully connected, tanh hidden layers, linear (or tanh) output; backprop by hand."""

    def __init__(
        self, sizes: list[int], rng: np.random.Generator, tanh_output: bool = False
    ) -> None:
        self.params: list[Array] = []
        for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
            last = i == len(sizes) - 2
            bound = 3e-3 if last else 1.0 / math.sqrt(n_in)  # DDPG's initialisation
            self.params.append(rng.uniform(-bound, bound, (n_in, n_out)))
            self.params.append(rng.uniform(-bound, bound, n_out))
        self.tanh_output = tanh_output

    def forward(self, x: Array) -> tuple[Array, list[Array]]:
        activations = [x]
        layers = len(self.params) // 2
        for i in range(layers):
            x = x @ self.params[2 * i] + self.params[2 * i + 1]
            if i < layers - 1 or self.tanh_output:
                x = np.tanh(x)
            activations.append(x)
        return x, activations

    def __call__(self, x: Array) -> Array:
        return self.forward(x)[0]

    def backward(self, activations: list[Array], grad: Array) -> tuple[list[Array], Array]:
        """Gradients of the parameters and of the input, given d(loss)/d(output)."""
        layers = len(self.params) // 2
        grads: list[Array] = [np.empty(0)] * len(self.params)
        for i in reversed(range(layers)):
            out = activations[i + 1]
            if i < layers - 1 or self.tanh_output:
                grad = grad * (1.0 - out * out)
            grads[2 * i] = activations[i].T @ grad
            grads[2 * i + 1] = grad.sum(axis=0)
            grad = grad @ self.params[2 * i].T
        return grads, grad

    def copy(self) -> MLP:
        other = MLP.__new__(MLP)
        other.params = [p.copy() for p in self.params]
        other.tanh_output = self.tanh_output
        return other

    def soft_update(self, source: MLP, tau: float) -> None:
        for target, p in zip(self.params, source.params, strict=True):
            target *= 1.0 - tau
            target += tau * p


class Adam:
    def __init__(self, params: list[Array], lr: float) -> None:
        self.params, self.lr = params, lr
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, grads: list[Array], b1: float = 0.9, b2: float = 0.999) -> None:
        self.t += 1
        c1, c2 = 1.0 - b1**self.t, 1.0 - b2**self.t
        for p, g, m, v in zip(self.params, grads, self.m, self.v, strict=True):
            m *= b1
            m += (1.0 - b1) * g
            v *= b2
            v += (1.0 - b2) * g * g
            p -= self.lr * (m / c1) / (np.sqrt(v / c2) + 1e-8)


# -- the policy -------------------------------------------------------------------------------
@dataclass(frozen=True)
class DDPGPolicy:
    """The trained actor: state normalisation, network, action bound."""

    center_m: Array
    scale_m: float
    payload_center_kg: float
    payload_scale_kg: float
    max_action_m: float
    params: list[Array]

    def state(self, positions_m: ArrayLike, payloads_kg: ArrayLike) -> Array:
        p = (np.asarray(positions_m, dtype=float).reshape(-1, 3) - self.center_m) / self.scale_m
        eta = np.broadcast_to(np.asarray(payloads_kg, dtype=float), (len(p),))
        eta = (eta - self.payload_center_kg) / self.payload_scale_kg
        return np.concatenate([p, eta[:, None]], axis=1)

    def action(self, positions_m: ArrayLike, payloads_kg: ArrayLike) -> Array:
        """The correction (n, 3) m to add to these ideal positions."""
        actor = MLP.__new__(MLP)
        actor.params, actor.tanh_output = self.params, True
        return actor(self.state(positions_m, payloads_kg)) * self.max_action_m

    def to_json(self) -> dict[str, Any]:
        return {
            "center_m": self.center_m.tolist(),
            "scale_m": self.scale_m,
            "payload_center_kg": self.payload_center_kg,
            "payload_scale_kg": self.payload_scale_kg,
            "max_action_m": self.max_action_m,
            "params": [p.tolist() for p in self.params],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DDPGPolicy:
        return cls(
            np.asarray(data["center_m"], dtype=float),
            float(data["scale_m"]),
            float(data["payload_center_kg"]),
            float(data["payload_scale_kg"]),
            float(data["max_action_m"]),
            [np.asarray(p, dtype=float) for p in data["params"]],
        )


@dataclass
class TrainingHistory:
    """Per episode: mean position error (m) and total reward, as the seed's figs. 3 and 5."""

    mean_error_m: list[float] = field(default_factory=list)
    total_reward: list[float] = field(default_factory=list)
    seconds: float = 0.0
    env_seconds: float = 0.0
    sigma: Array | None = None


def train_ddpg(
    env: PathEnvironment,
    episodes: int,
    payload_range_kg: tuple[float, float],
    seed: int = 0,
    config: DDPGConfig | None = None,
    on_episode: Callable[[int, float], None] | None = None,
) -> tuple[DDPGPolicy, TrainingHistory]:
    """Train on ``episodes`` passes (the first a warm-up without updates); seeded.

    Runs with one BLAS thread: its matrices are a few dozen wide, and threads fighting
    over two loaded cores made an update ten times slower.
    """
    with threadpool_limits(limits=1):
        return _train(env, episodes, payload_range_kg, seed, config, on_episode)


def _train(
    env: PathEnvironment,
    episodes: int,
    payload_range_kg: tuple[float, float],
    seed: int,
    config: DDPGConfig | None,
    on_episode: Callable[[int, float], None] | None,
) -> tuple[DDPGPolicy, TrainingHistory]:
    cfg = config if config is not None else DDPGConfig()
    if episodes < 2:
        raise ValueError(f"DDPG needs at least 2 episodes (one warm-up), got {episodes}")
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    history = TrainingHistory()
    actor = MLP([4, cfg.hidden, cfg.hidden, 3], rng, tanh_output=True)
    critic = MLP([7, cfg.hidden, cfg.hidden, 1], rng)
    actor_target, critic_target = actor.copy(), critic.copy()
    actor_opt, critic_opt = Adam(actor.params, cfg.actor_lr), Adam(critic.params, cfg.critic_lr)
    size = cfg.buffer
    buf_s, buf_a = np.zeros((size, 4)), np.zeros((size, 3))
    buf_e, buf_s2, buf_done = np.zeros((size, 3)), np.zeros((size, 4)), np.zeros(size)
    stored = 0
    low, high = payload_range_kg
    policy: DDPGPolicy | None = None
    covariance = (
        np.asarray(cfg.covariance_m2, dtype=float)
        if cfg.covariance_m2 is not None
        else cfg.tracker_sigma_m**2 * np.eye(3)
    )
    sigma_inv = np.linalg.inv(covariance)
    history.sigma = covariance
    reward_scale = 1.0
    noise = cfg.noise_m
    env_s = 0.0

    def rewards(errors: Array) -> Array:
        d = np.sqrt(np.einsum("ni,ij,nj->n", errors, sigma_inv, errors))
        return -reward_scale * d

    for episode in range(episodes):
        t0 = time.perf_counter()
        states = np.asarray(env.begin(episode), dtype=float)
        env_s += time.perf_counter() - t0
        if policy is None:
            center = 0.5 * (states[:, :3].min(axis=0) + states[:, :3].max(axis=0))
            scale = float(max(np.abs(states[:, :3] - center).max(), 1e-3))
            policy = DDPGPolicy(
                center,
                scale,
                0.5 * (low + high),
                max(0.5 * (high - low), 0.1),
                cfg.max_action_m,
                actor.params,
            )
        s_all = policy.state(states[:, :3], states[:, 3])
        errors = []
        for t in range(len(states)):
            if episode == 0:
                a_n = np.zeros(3)  # the robot's own error: Σ and σ of eq. 8-9
            elif episode <= cfg.random_episodes:
                a_n = rng.uniform(-1.0, 1.0, 3)  # the critic sees the whole action range
            else:
                a_n = actor(s_all[t : t + 1])[0]
                if noise > 0.0:
                    a_n = a_n + (noise / cfg.max_action_m) * rng.standard_normal(3)
                a_n = np.clip(a_n, -1.0, 1.0)
            t0 = time.perf_counter()
            measured = np.asarray(env.act(t, a_n * cfg.max_action_m), dtype=float)
            env_s += time.perf_counter() - t0
            error = measured - states[t, :3]
            errors.append(error)
            i = stored % size
            last = t == len(states) - 1
            buf_s[i], buf_a[i], buf_e[i] = s_all[t], a_n, error
            buf_s2[i], buf_done[i] = s_all[t if last else t + 1], float(last)
            stored += 1
            if episode == 0:
                continue  # warm-up: Σ and σ come from this episode
            critic_only = episode <= cfg.random_episodes
            for _ in range(cfg.updates_per_step):
                _update(
                    critic_only,
                    rng,
                    min(stored, size),
                    cfg,
                    actor,
                    critic,
                    actor_target,
                    critic_target,
                    actor_opt,
                    critic_opt,
                    buf_s,
                    buf_a,
                    buf_e,
                    buf_s2,
                    buf_done,
                    rewards,
                )
        e = np.array(errors)
        if episode == 0:
            reward_scale = 1.0
            reward_scale = 1.0 / float(np.mean(-rewards(e)))
        history.mean_error_m.append(float(np.linalg.norm(e, axis=1).mean()))
        history.total_reward.append(float(rewards(e).sum()))
        if episode > cfg.random_episodes:
            noise = max(noise * cfg.noise_decay, cfg.noise_floor_m)
        if on_episode is not None:
            on_episode(episode, history.mean_error_m[-1])
    assert policy is not None
    history.seconds = time.perf_counter() - started
    history.env_seconds = env_s
    final = DDPGPolicy(
        policy.center_m,
        policy.scale_m,
        policy.payload_center_kg,
        policy.payload_scale_kg,
        policy.max_action_m,
        [p.copy() for p in actor.params],
    )
    return final, history


def _update(
    critic_only: bool,
    rng: np.random.Generator,
    n: int,
    cfg: DDPGConfig,
    actor: MLP,
    critic: MLP,
    actor_target: MLP,
    critic_target: MLP,
    actor_opt: Adam,
    critic_opt: Adam,
    buf_s: Array,
    buf_a: Array,
    buf_e: Array,
    buf_s2: Array,
    buf_done: Array,
    rewards: Callable[[Array], Array],
) -> None:
    """One DDPG step on a minibatch: critic to the target (eq. 5), actor by eq. 7."""
    idx = rng.integers(0, n, min(cfg.batch, n))
    s, a, s2, done = buf_s[idx], buf_a[idx], buf_s2[idx], buf_done[idx]
    r = rewards(buf_e[idx])
    y = r
    if cfg.gamma > 0.0:
        q2 = critic_target(np.concatenate([s2, actor_target(s2)], axis=1))[:, 0]
        y = r + cfg.gamma * (1.0 - done) * q2
    q, cache = critic.forward(np.concatenate([s, a], axis=1))
    grads, _ = critic.backward(cache, (2.0 / len(idx)) * (q[:, 0] - y)[:, None])
    critic_opt.step(grads)
    critic_target.soft_update(critic, cfg.tau)
    if critic_only:
        return
    a_pred, actor_cache = actor.forward(s)
    _, critic_cache = critic.forward(np.concatenate([s, a_pred], axis=1))
    _, grad_in = critic.backward(critic_cache, np.full((len(idx), 1), -1.0 / len(idx)))
    actor_grads, _ = actor.backward(actor_cache, grad_in[:, 4:])
    actor_opt.step(actor_grads)
    actor_target.soft_update(actor, cfg.tau)
