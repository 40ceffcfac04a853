"""A frontier planner's next motion as an extra observation of the policy (beyond the paper).

A policy with ``PolicyConfig.guide = "frontier"`` also reads ``hint``: the one-hot (3,) motion
that :class:`~activerir.agents.frontier.FrontierAgent` would take now, planned on the map the
agent has built from its own observations (its map crops and pose readings; nothing
privileged). The policy still chooses every action; the hint only makes good navigation easy
to learn, so that training can spend its few steps on *when* to sample.

:class:`FrontierGuide` keeps the planner's per-episode maps; :class:`GuidedVectorEnv` adds the
hint to a vector env's observations (training), and
:class:`~activerir.agents.policy.PolicyAgent` adds it itself (evaluation, ``explore``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from activerir.env.config import MOTIONS
from activerir.models.policy import HINT_KEY


class FrontierGuide:
    """Frontier's next motion for each of B episodes, as a (B, 3) float32 one-hot.

    Call :meth:`hints` with every observation of the episodes (batched) and the step's infos
    (for ``collision``), then :meth:`taken` with the actions actually taken, so the planner's
    collision bookkeeping follows the policy's moves rather than its own proposals.
    """

    def __init__(self, time_budget: int, sample_budget: int, map_cell: float, map_size: int,
                 seed: int | None = None) -> None:
        from activerir.agents.frontier import FrontierAgent

        self.planner = FrontierAgent(time_budget, sample_budget, seed, map_cell=map_cell,
                                     map_size=map_size)

    @classmethod
    def for_env(cls, cfg: Any, seed: int | None = None) -> FrontierGuide:
        """A guide for an environment of config ``cfg`` (an ``EnvConfig``)."""
        return cls(cfg.time_budget, cfg.sample_budget, cfg.map_cell, cfg.map_size, seed)

    def hints(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None
              ) -> np.ndarray:
        """(B, 3) one-hot of the planner's motion for batched observations ``obs``."""
        motion = np.asarray(self.planner.act(obs, info), np.int64).reshape(-1) // 2
        out = np.zeros((len(motion), len(MOTIONS)), np.float32)
        out[np.arange(len(motion)), motion] = 1.0
        return out

    def taken(self, actions: np.ndarray) -> None:
        """The actions (B,) the episodes took after the last :meth:`hints`."""
        motions = np.asarray(actions, np.int64).reshape(-1) // 2
        if len(motions) == len(self.planner._last_motion):
            self.planner._last_motion = motions.copy()


def hash_seed(*parts: Any) -> int:
    """One 63-bit seed from several (None counts as 0), stable across processes."""
    ss = np.random.SeedSequence([0 if p is None else int(np.sum(p)) for p in parts])
    return int(ss.generate_state(2, np.uint64)[0] >> np.uint64(1))


class GuidedVectorEnv:
    """A vector env whose observations also carry :data:`HINT_KEY` (a :class:`FrontierGuide`'s
    hint); everything else is the wrapped env's. ``get_state`` / ``set_state`` hold the
    guide's planner state beside the wrapped env's, so a resumed run continues its episodes."""

    def __init__(self, env: Any, seed: int | None = None) -> None:
        self.env, self.seed = env, seed
        self.guide = FrontierGuide.for_env(env.config, seed)
        self._hint = np.zeros((env.num_envs, len(MOTIONS)), np.float32)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The wrapped env's reset; a seeded reset also reseeds the guide (its planner's random
        turns), so seeded episodes repeat exactly (a validation run after run)."""
        obs, infos = self.env.reset(**kwargs)
        if kwargs.get("seed") is not None:
            self.guide = FrontierGuide.for_env(self.env.config, hash_seed(self.seed,
                                                                          kwargs["seed"]))
        self._hint = self.guide.hints(obs, None)
        return {**obs, HINT_KEY: self._hint}, infos

    def get_state(self) -> dict[str, Any]:
        """The wrapped env's state, the guide's planner state and the last hint."""
        return {"env": self.env.get_state(), "guide": self.guide.planner.state_dict(),
                "hint": self._hint.copy()}

    def set_state(self, state: dict[str, Any]) -> dict[str, np.ndarray]:
        """Restore :meth:`get_state`; returns the current observation (with its hint)."""
        if "guide" not in state:
            raise ValueError("this state has no guide in it (saved by an unguided env)")
        obs = self.env.set_state(state["env"])
        self.guide.planner.load_state_dict(state["guide"])
        self._hint = np.asarray(state["hint"], np.float32).copy()
        return {**obs, HINT_KEY: self._hint}

    def step(self, actions: np.ndarray) -> tuple[Any, ...]:
        self.guide.taken(actions)
        obs, rew, term, trunc, infos = self.env.step(actions)
        self._hint = self.guide.hints(obs, infos)
        return {**obs, HINT_KEY: self._hint}, rew, term, trunc, infos


def bench_guide(scenes: list[Any], batched_steps_per_s: float, num_envs: int = 64,
                image_size: int = 64, steps: int = 200, seed: int = 0) -> dict[str, float]:
    """The guided env's speed (``fast-guided``'s hint) on ``scenes``: ``steps`` batched steps
    of ``num_envs`` episodes without the acoustic reward, with actions that follow the hint
    four times in five, as a guided policy does; ``guide_ms_per_env_step`` is its cost over
    ``batched_steps_per_s``, the plain batched env's rate on the same scenes
    (:func:`activerir.env.bench.bench_env`, measured in the same run)."""
    import time

    from activerir.env.bench import NO_ACOUSTIC
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv

    rng = np.random.default_rng(seed)
    env = GuidedVectorEnv(ActiveAcousticSamplingVectorEnv(
        num_envs, scenes=scenes, reward=NO_ACOUSTIC, image_size=image_size), seed=seed)
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        motion = np.where(rng.random(num_envs) < 0.8, obs[HINT_KEY].argmax(axis=1),
                          rng.integers(len(MOTIONS), size=num_envs))
        obs = env.step(motion * 2 + (rng.random(num_envs) < 0.1))[0]
    rate = steps * num_envs / (time.perf_counter() - t0)
    return {"guided_steps_per_s": rate,
            "guide_ms_per_env_step": 1e3 * (1 / rate - 1 / batched_steps_per_s),
            "guided_over_batched": rate / batched_steps_per_s}


__all__ = ["HINT_KEY", "FrontierGuide", "GuidedVectorEnv", "bench_guide"]
