"""Heuristic baselines of the paper (Sec. V-B) and of its ablations.

- :class:`RandomAgent`: uniform over the 6 actions.
- :class:`ForwardAgent`: moves forward, turns (left or right at random) when blocked, samples
  every T / N steps.
- :class:`GreedyAgent`: a random walk that samples at each of its first N steps.
- :class:`UniformAgent`: samples every T / N steps while it navigates by a forward-biased random
  walk (forward 60 %, turns otherwise, always a turn after a collision): sampling at fixed
  intervals, whatever the navigation.
- :class:`~activerir.agents.frontier.FrontierAgent`: frontier exploration on its own map.
"""

from __future__ import annotations

import numpy as np

from activerir.agents.base import Agent
from activerir.env.config import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT


class RandomAgent(Agent):
    name = "random"

    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        return self.rng.integers(3, size=len(collided))

    def samples(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.rng.random(len(self.steps)) < 0.5


class ForwardAgent(Agent):
    name = "forward"

    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        return np.where(collided, self.random_turns(len(collided)), MOVE_FORWARD)


class GreedyAgent(Agent):
    name = "greedy"

    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        return self.rng.integers(3, size=len(collided))

    def samples(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.steps < self.sample_budget


class UniformAgent(Agent):
    name = "uniform"
    forward_probability = 0.6

    def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
        b = len(collided)
        u = self.rng.random(b)
        walk = np.where(u < self.forward_probability, MOVE_FORWARD,
                        np.where(u < (1 + self.forward_probability) / 2, TURN_LEFT, TURN_RIGHT))
        return np.where(collided, self.random_turns(b), walk)
