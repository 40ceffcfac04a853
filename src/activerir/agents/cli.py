"""Agent sub-commands: ``activerir rollout``, episodes of a baseline recorded as JSON and PNG."""

from __future__ import annotations

from dataclasses import dataclass

from activerir.agents import expand_agents
from activerir.env.config import EnvConfig


@dataclass(frozen=True)
class RolloutArgs:
    """activerir rollout"""

    agent: str = "random"  # baseline name, all (every baseline), a policy .pt; comma-separated
    split: str = "test"  # split whose scenes the episodes run on
    episodes: int = 4  # episodes per agent (episode i is seeded seed + i)
    out: str = "rollouts"  # output folder: OUT/AGENT/episode_III.json and .png, summary.*
    profile: str = "cpu"  # dataset profile: tiny, cpu or paper
    root: str = "data"  # dataset root
    seed: int = 0  # seed of the first episode
    time_budget: int = EnvConfig.time_budget  # T, steps per episode
    sample_budget: int = EnvConfig.sample_budget  # N, echo samples per episode
    pictures: bool = True  # write a PNG per episode
    model: str = "nearest"  # reward/final-error model: nearest, default (level-cpu), .pt


def cmd_rollout(a: RolloutArgs) -> int:
    from activerir.agents.rollout import run_rollouts
    from activerir.data.build import load_split
    from activerir.env.config import EnvConfig
    from activerir.env.environment import load_scenes
    from activerir.env.tables import build_env_tables

    try:
        names = expand_agents(a.agent)
    except ValueError as exc:
        raise SystemExit(f"--{exc}") from None
    try:
        scenes = load_scenes(a.split, a.profile, None, load_split(a.split, a.profile, a.root))
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise SystemExit(str(exc)) from None
    import torch

    from activerir.models.acoustic import acoustic_model_from_spec

    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    model = acoustic_model_from_spec(a.model, scenes[0].spec_profile)  # ValueError: a message
    config = EnvConfig(time_budget=a.time_budget, sample_budget=a.sample_budget)
    tables = build_env_tables(scenes, config)  # shared by every agent's episodes
    for name in names:
        table = run_rollouts(name, a.split, a.episodes, a.out, profile=a.profile, scenes=scenes,
                             seed=a.seed, pictures=a.pictures, config=config, tables=tables,
                             model=model)
        print(table)
    return 0


COMMANDS = {
    "rollout": (RolloutArgs, cmd_rollout,
                "run a baseline agent for episodes; one JSON and PNG per episode", ()),
}
