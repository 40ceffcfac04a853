"""Agents for the active acoustic sampling task: one ``act(obs, info=None)`` interface,
single and batched (:mod:`activerir.agents.base`), the paper's heuristic baselines and
frontier exploration, and rollouts that record what they did."""

from __future__ import annotations

from activerir.agents.base import Agent
from activerir.agents.baselines import ForwardAgent, GreedyAgent, RandomAgent, UniformAgent
from activerir.agents.frontier import FrontierAgent
from activerir.agents.policy import PolicyAgent
from activerir.env.config import EnvConfig

BASELINES: dict[str, type[Agent]] = {
    "random": RandomAgent,
    "forward": ForwardAgent,
    "greedy": GreedyAgent,
    "uniform": UniformAgent,
    "frontier": FrontierAgent,
}


def is_policy_path(name: str) -> bool:
    """Whether an agent name is a policy checkpoint (a ``.pt`` file from train-policy)."""
    return name.endswith(".pt")


def expand_agents(spec: str) -> list[str]:
    """Agent names from a comma-separated spec: baselines, ``all`` (every baseline) and policy
    checkpoints (``.pt``); ValueError naming the first unknown name or missing checkpoint."""
    from pathlib import Path

    names: list[str] = []
    for item in spec.split(","):
        names += list(BASELINES) if item == "all" else [item]
    for name in names:
        if is_policy_path(name):
            if not Path(name).exists():
                raise ValueError(f"agent {name!r}: no such policy checkpoint")
        elif name not in BASELINES:
            raise ValueError(f"agent {name!r} is not a baseline; expected one of "
                             f"{', '.join(BASELINES)}, all, or a policy checkpoint (.pt)")
    return names


def make_agent(name: str, config: EnvConfig | None = None, seed: int | None = None
               ) -> Agent | PolicyAgent:
    """A baseline by name, or a trained policy given as its checkpoint path (``*.pt``), set
    up for an environment of ``config`` (budgets, map geometry)."""
    if is_policy_path(name):
        return PolicyAgent.load(name, seed=seed, config=config)
    if name not in BASELINES:
        raise ValueError(f"unknown agent {name!r}; available: {', '.join(BASELINES)} or a "
                         "policy checkpoint (.pt) from activerir train-policy")
    cfg = config or EnvConfig()
    kwargs: dict[str, object] = {"time_budget": cfg.time_budget,
                                 "sample_budget": cfg.sample_budget, "seed": seed}
    if name == "frontier":
        kwargs |= {"map_cell": cfg.map_cell, "map_size": cfg.map_size}
    return BASELINES[name](**kwargs)  # type: ignore[arg-type]


__all__ = ["BASELINES", "Agent", "ForwardAgent", "FrontierAgent", "GreedyAgent",
           "PolicyAgent", "RandomAgent", "UniformAgent", "expand_agents", "is_policy_path",
           "make_agent"]
