"""The PPO core every sampling policy and reward ablation trains with (one copy, tested).

PPO (Schulman et al. 2017) with generalised advantage estimation, a recurrent actor-critic and
DD-PPO's decentralised scheme (Wijmans et al. 2020): every process collects its own rollouts
and gradients are averaged with ``torch.distributed`` before each optimizer step, advantages
normalised with the mean and variance over all processes.

Rollouts come from the Gymnasium vector environment in next-step autoreset mode: the step after
an episode ends only resets that environment (its action is ignored, its reward is 0), so that
step is marked invalid and left out of the loss, and the episode's last real step is terminal
(T is in the observation as ``time_left``, so ending at T is part of the task, not a
truncation to bootstrap through).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from activerir.env.core import episode_starts
from activerir.models.policy import ActiveRIRPolicy
from activerir.training.distributed import DistInfo, all_reduce_mean, average_gradients


@dataclass(frozen=True)
class PPOConfig:
    """PPO settings (defaults: habitat-lab's DD-PPO where the public ActiveRIR code differs,
    see ``reference.md`` Sec. 3)."""

    rollout_steps: int = 128
    """steps per environment per rollout"""
    epochs: int = 2
    """passes over each rollout"""
    minibatches: int = 2
    """minibatches per pass (split by environment: each keeps whole sequences)"""
    clip: float = 0.2
    """PPO ratio clip"""
    value_coef: float = 0.5
    """value loss weight"""
    entropy_coef: float = 0.01
    """entropy bonus weight"""
    lr: float = 2.5e-4
    """Adam learning rate"""
    eps: float = 1e-5
    """Adam epsilon"""
    max_grad_norm: float = 0.5
    """gradient norm clip"""
    gamma: float = 0.99
    """discount. The acoustic reward is the drop of the error a sample brings, so its
    undiscounted sum over an episode is the start's error minus the final one whenever the
    samples are taken; below 1 the same drop is worth more early, which favours sampling early
    over a lower final error (1: the return is the episode's whole drop)"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    reward_scale: float = 0.01
    """rewards are multiplied by this before learning (the paper's weights give returns in the
    hundreds; the value head learns scaled returns)"""
    critic_lr: float = 0.0
    """the critic head's own Adam learning rate (0: ``lr``); beyond the paper: after a warm
    start from imitation the head has never been trained, and at the actor's small rate it
    stays below what a linear fit of the same inputs explains (``scripts/ppo_diagnostics.py``)"""
    critic_warmup: int = 0
    """the first this many updates train the critic's head alone (the actor, and everything it
    reads, unchanged): for PPO from an imitated policy, whose critic has never been trained
    and would otherwise steer the first updates with noise advantages; beyond the paper"""

    def __post_init__(self) -> None:
        if not (0.0 < self.gamma <= 1.0 and 0.0 <= self.gae_lambda <= 1.0):
            raise ValueError(f"gamma {self.gamma} and gae_lambda {self.gae_lambda}: expected "
                             "0 < gamma <= 1 and 0 <= gae_lambda <= 1")
        if not (self.critic_lr >= 0 and math.isfinite(self.critic_lr)):
            raise ValueError(f"critic_lr {self.critic_lr}: expected >= 0 (0: the actor's lr)")
        if self.rollout_steps < 1 or self.epochs < 1 or self.minibatches < 1:
            raise ValueError(f"rollout_steps {self.rollout_steps}, epochs {self.epochs} and "
                             f"minibatches {self.minibatches} must be >= 1")


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
                last_value: torch.Tensor, gamma: float, lam: float
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and returns of a (L, B) rollout.

    ``dones[t]`` is True when the episode ended with step t (no bootstrapping through it);
    ``last_value`` (B,) is the value of the observation after the last step.
    """
    steps = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(steps)):
        live = 1.0 - dones[t].to(rewards.dtype)
        delta = rewards[t] + gamma * next_value * live - values[t]
        running = delta + gamma * lam * live * running
        adv[t] = running
        next_value = values[t]
    return adv, adv + values


class RolloutBuffer:
    """One rollout of B environments: observations, actions, log-probabilities, values,
    rewards, episode ends, starts and validity, plus the GRU state before its first step."""

    def __init__(self, steps: int, num_envs: int, obs_space: dict[str, tuple[tuple, np.dtype]],
                 hidden: int) -> None:
        self.steps, self.num_envs = steps, num_envs
        self.obs = {k: torch.zeros((steps, num_envs, *shape), dtype=torch.from_numpy(
            np.zeros(0, dtype)).dtype) for k, (shape, dtype) in obs_space.items()}
        z = lambda dtype=torch.float32: torch.zeros(steps, num_envs, dtype=dtype)  # noqa: E731
        self.actions, self.logp, self.values = z(torch.int64), z(), z()
        self.rewards, self.dones, self.starts, self.valid = z(), z(torch.bool), z(torch.bool), \
            z(torch.bool)
        self.state0 = torch.zeros(num_envs, hidden)

    @classmethod
    def for_policy(cls, steps: int, num_envs: int, policy: ActiveRIRPolicy, space: Any
                   ) -> RolloutBuffer:
        """A buffer for ``policy``'s inputs (:meth:`ActiveRIRPolicy.inputs`) from a single
        environment's ``Dict`` space."""
        return cls(steps, num_envs, policy.input_space(space), policy.config.hidden)

    def put_obs(self, t: int, inputs: dict[str, torch.Tensor]) -> None:
        for k in self.obs:
            self.obs[k][t] = inputs[k]


OnStep = Callable[[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]], None]


def record_step(buf: RolloutBuffer, t: int, rew: np.ndarray, trunc: np.ndarray,
                pending: np.ndarray, infos: dict[str, Any], on_step: OnStep | None = None
                ) -> np.ndarray:
    """Step ``t``'s rewards, validity and episode ends into ``buf``; returns the new pending.

    An environment that was ``pending`` (truncated on the previous step) spent this step on
    its autoreset: the step is invalid (no reward, left out of the loss) and an episode end
    (GAE does not chain across it), as is the step that truncated an episode. ``on_step``
    gets the rewards, validity, truncations and infos. Every rollout collector records here.
    """
    valid = ~pending
    buf.rewards[t] = torch.as_tensor(np.where(valid, rew, 0.0), dtype=torch.float32)
    buf.valid[t] = torch.as_tensor(valid)
    buf.dones[t] = torch.as_tensor(trunc | pending)
    if on_step is not None:
        on_step(rew, valid, trunc, infos)
    return trunc.copy()


def collect_rollout(env: Any, policy: ActiveRIRPolicy, buf: RolloutBuffer,
                    obs: dict[str, np.ndarray], state: torch.Tensor, pending: np.ndarray,
                    generator: torch.Generator | None = None,
                    on_step: OnStep | None = None,
                    ) -> tuple[dict[str, np.ndarray], torch.Tensor, np.ndarray]:
    """Fill ``buf`` with ``buf.steps`` steps of the vector env ``env``, the policy acting.

    ``obs`` is the current observation, ``state`` the GRU state, ``pending`` (B,) which
    environments await their autoreset step (invalid: left out of the loss). ``on_step``
    gets each step's rewards, validity, truncations and infos (without the acoustic term when
    the environment defers it: ``env.core.defer_acoustic``; the buffer gets it at the end).
    Returns the new obs, state and pending, to continue from.
    """
    buf.state0 = state.clone()
    core = getattr(env, "core", None)
    deferred = bool(getattr(core, "defer_acoustic", False))
    first_call = core.calls if deferred else 0  # type: ignore[union-attr]
    for t in range(buf.steps):
        o = policy.inputs(obs)
        starts = episode_starts(o)
        buf.put_obs(t, o)
        buf.starts[t] = starts
        action, logp, value, state = policy.act(o, state, starts, generator=generator)
        obs, rew, _, trunc, infos = env.step(action.numpy())
        buf.actions[t], buf.logp[t], buf.values[t] = action, logp, value
        pending = record_step(buf, t, rew, trunc, pending, infos, on_step)
    if deferred:  # the acoustic rewards of the whole rollout, in batches (see EpisodeBatch)
        for call, row, r in core.flush_acoustic():  # type: ignore[union-attr]
            buf.rewards[call - first_call, row] += r
    return obs, state, pending


def bootstrap_value(policy: ActiveRIRPolicy, obs: dict[str, np.ndarray], state: torch.Tensor
                    ) -> torch.Tensor:
    """(B,) the critic's value of the observation after a rollout (GAE's last_value)."""
    o = policy.inputs(obs)
    with torch.no_grad():
        _, value, _ = policy({k: v[None] for k, v in o.items()}, state,
                             episode_starts(o)[None])
    return value[0]


def make_optimizer(policy: ActiveRIRPolicy, cfg: PPOConfig) -> torch.optim.Adam:
    """Adam over the policy's trainable parameters; with ``cfg.critic_lr`` the critic's head
    in a second parameter group at that rate."""
    params = policy.trainable_parameters()
    if not cfg.critic_lr:
        return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.eps)
    critic = {id(p) for p in policy.critic.parameters()}
    return torch.optim.Adam([{"params": [p for p in params if id(p) not in critic]},
                             {"params": [p for p in params if id(p) in critic],
                              "lr": cfg.critic_lr}], lr=cfg.lr, eps=cfg.eps)


def explained_variance(values: torch.Tensor, returns: torch.Tensor, valid: torch.Tensor
                       ) -> float:
    """1 - Var(returns - values) / Var(returns) over the valid steps (1: a perfect critic,
    0: no better than the mean, below 0: worse)."""
    v, g = values[valid], returns[valid]
    var = float(g.var(unbiased=False)) if len(g) else 0.0
    return float("nan") if var == 0 else 1.0 - float((g - v).var(unbiased=False)) / var


def ppo_update(policy: ActiveRIRPolicy, opt: torch.optim.Optimizer, buf: RolloutBuffer,
               last_value: torch.Tensor, cfg: PPOConfig, info: DistInfo,
               generator: torch.Generator | None = None, critic_only: bool = False
               ) -> dict[str, float]:
    """PPO epochs over one rollout; returns mean losses and statistics (``losses/...``).
    ``critic_only``: only the critic's head learns, from the value loss (a warm-up)."""
    adv, ret = compute_gae(buf.rewards * cfg.reward_scale, buf.values, buf.dones,
                           last_value, cfg.gamma, cfg.gae_lambda)
    ev = explained_variance(buf.values, ret, buf.valid)
    valid = buf.valid.to(torch.float32)
    # advantage normalisation over the valid steps of every process (DD-PPO)
    stats = torch.stack([(adv * valid).sum(), (adv * adv * valid).sum(), valid.sum()])
    stats = all_reduce_mean(stats, info) * info.world_size
    mean = stats[0] / stats[2].clamp(min=1)
    std = (stats[1] / stats[2].clamp(min=1) - mean ** 2).clamp(min=1e-8).sqrt()
    adv = (adv - mean) / (std + 1e-8)

    b = buf.num_envs
    per = max(1, b // cfg.minibatches)
    log: dict[str, list[float]] = {}
    for _ in range(cfg.epochs):
        order = torch.randperm(b, generator=generator)
        for start in range(0, b, per):
            cols = order[start: start + per]
            obs = {k: v[:, cols] for k, v in buf.obs.items()}
            logits, values, _ = policy(obs, buf.state0[cols], buf.starts[:, cols])
            logp_all = torch.log_softmax(logits, -1)  # (L, b, A)
            logp = logp_all.gather(-1, buf.actions[:, cols, None])[..., 0]
            ratio = torch.exp(logp - buf.logp[:, cols])
            a = adv[:, cols]
            m = valid[:, cols]
            n = m.sum().clamp(min=1)
            surrogate = torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a)
            policy_loss = -(surrogate * m).sum() / n
            value_loss = 0.5 * (((values - ret[:, cols]) ** 2) * m).sum() / n
            entropy = (-(logp_all.exp() * logp_all).sum(-1) * m).sum() / n
            loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
            opt.zero_grad(set_to_none=True)
            if critic_only:  # gradients reach the critic's head alone (Adam skips None)
                grads = torch.autograd.grad(cfg.value_coef * value_loss,
                                            list(policy.critic.parameters()))
                for p, g in zip(policy.critic.parameters(), grads, strict=True):
                    p.grad = g
            else:
                loss.backward()
            average_gradients(policy.trainable_parameters(), info)
            grad_norm = torch.nn.utils.clip_grad_norm_(policy.trainable_parameters(),
                                                       cfg.max_grad_norm)
            opt.step()
            with torch.no_grad():
                clip_frac = ((((ratio - 1).abs() > cfg.clip).float() * m).sum() / n)
                approx_kl = (((ratio - 1) - torch.log(ratio)) * m).sum() / n
            for k, v in (("losses/policy", policy_loss), ("losses/value", value_loss),
                         ("losses/entropy", entropy), ("losses/clip_fraction", clip_frac),
                         ("losses/approx_kl", approx_kl), ("losses/grad_norm", grad_norm)):
                log.setdefault(k, []).append(float(v.detach()))
    out = {k: float(np.mean(v)) for k, v in log.items()}
    out["losses/explained_variance"] = ev  # the critic's, on this rollout before the update
    return out


__all__ = ["PPOConfig", "RolloutBuffer", "bootstrap_value", "collect_rollout", "compute_gae",
           "explained_variance", "make_optimizer", "ppo_update", "record_step"]
