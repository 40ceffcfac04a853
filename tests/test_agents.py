"""The baseline agents on the real tiny dataset: budgets, sampling schedules, their motion rules,
the batched interface, and frontier exploration out-exploring a random walk."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from activerir.agents import BASELINES, make_agent
from activerir.env import ActiveAcousticSamplingEnv, ActiveAcousticSamplingVectorEnv, EnvConfig
from activerir.env.config import MOVE_FORWARD
from activerir.env.tables import build_env_tables

NO_ACOUSTIC = {"acoustic": 0.0}


@pytest.fixture(scope="module")
def tables(tiny_data):
    return {s: build_env_tables(tiny_data[s], EnvConfig()) for s in ("train", "test")}


def episode(env, agent, seed):
    """Run one episode; returns the actions, the infos after each step and the last info."""
    obs, info = env.reset(seed=seed)
    actions, infos, done = [], [], False
    while not done:
        a = agent.act(obs, info)
        assert isinstance(a, int) and 0 <= a < 6
        obs, _, _, done, info = env.step(a)
        actions.append(a)
        infos.append(info)
    return np.array(actions), infos


@pytest.mark.parametrize("name", list(BASELINES))
def test_baseline_runs_an_episode_within_budgets(tiny_data, tables, name):
    env = ActiveAcousticSamplingEnv(scenes=tiny_data["train"], profile="tiny",
                                    tables=tables["train"], time_budget=40, sample_budget=4)
    actions, infos = episode(env, make_agent(name, env.config, seed=0), seed=0)
    assert len(actions) == 40
    steps = infos[-1]["context"]["step"]
    assert 1 <= len(steps) <= 4
    if name in ("forward", "uniform", "frontier"):  # every T / N = 10 steps, from the first
        np.testing.assert_array_equal(steps, [0, 10, 20, 30])
        np.testing.assert_array_equal(np.flatnonzero(actions % 2), [0, 10, 20, 30])
    if name == "greedy":  # at each of the first N steps
        np.testing.assert_array_equal(steps, [0, 1, 2, 3])
        np.testing.assert_array_equal(np.flatnonzero(actions % 2), [0, 1, 2, 3])
    if name == "random":  # uniform over the 6 actions: some of each motion and of Sample
        assert set(actions // 2) == {0, 1, 2} and 0 < (actions % 2).sum() < 40


def test_forward_moves_ahead_and_turns_only_when_blocked(tiny_data, tables):
    env = ActiveAcousticSamplingEnv(scenes=tiny_data["train"], profile="tiny",
                                    tables=tables["train"], time_budget=60, reward=NO_ACOUSTIC)
    for seed in range(3):
        actions, infos = episode(env, make_agent("forward", env.config, seed=seed), seed=seed)
        collided = np.array([i["collision"] for i in infos])
        turned = actions[1:] // 2 != MOVE_FORWARD
        np.testing.assert_array_equal(turned, collided[:-1])
        assert actions[0] // 2 == MOVE_FORWARD


def test_collisions_are_inferred_without_info(tiny_data, tables):
    """Given observations only, an agent notices a blocked move from the unchanged pose."""
    env = ActiveAcousticSamplingEnv(scenes=tiny_data["train"], profile="tiny",
                                    tables=tables["train"], time_budget=30, reward=NO_ACOUSTIC)
    agent = make_agent("forward", env.config, seed=1)
    obs, _ = env.reset(seed=1)
    actions, collided = [], []
    for _ in range(30):
        a = agent.act(obs)
        obs, _, _, _, info = env.step(a)
        actions.append(a)
        collided.append(info["collision"])
    assert any(collided)
    np.testing.assert_array_equal(np.array(actions[1:]) // 2 != MOVE_FORWARD, collided[:-1])


def test_agents_act_on_batches_across_autoresets(tiny_data, tables):
    b = 4
    venv = ActiveAcousticSamplingVectorEnv(b, scenes=tiny_data["train"], profile="tiny",
                                           tables=tables["train"], time_budget=20,
                                           sample_budget=4, reward=NO_ACOUSTIC)
    for name in BASELINES:
        agent = make_agent(name, venv.config, seed=0)
        obs, info = venv.reset(seed=0)
        counts = np.zeros(b, int)
        for _ in range(45):  # two episodes and a bit: the agents see the autoresets
            a = agent.act(obs, info)
            assert a.shape == (b,) and a.dtype.kind == "i"
            obs, _, _, trunc, info = venv.step(a)
            if trunc.any():
                counts[trunc] = info["context_count"][trunc]
        assert (counts >= 1).all() and (counts <= 4).all()
        if name in ("forward", "uniform", "frontier", "greedy"):
            assert (counts == 4).all(), name  # steps 0, 5, 10, 15 (greedy: 0..3)


@pytest.mark.parametrize("split", ["train", "test"])
def test_frontier_explores_more_than_random(tiny_data, tables, split):
    """Over the same 30 steps from the same starts, frontier exploration sees more area."""
    env = ActiveAcousticSamplingEnv(scenes=tiny_data[split], profile="tiny",
                                    tables=tables[split], time_budget=30, reward=NO_ACOUSTIC)
    area = {}
    for name in ("random", "frontier"):
        area[name] = np.array([episode(env, make_agent(name, env.config, seed=s), s)[1][-1][
            "explored_area"] for s in range(6)])
    assert area["frontier"].mean() > 1.25 * area["random"].mean(), area
    assert (area["frontier"] >= area["random"]).sum() >= 5, area


@pytest.mark.slow
def test_sb3_ppo_runs_2048_steps(tiny_root):
    """Stable-Baselines3's PPO with MultiInputPolicy trains on the environment (extra: sb3)."""
    pytest.importorskip("stable_baselines3")
    script = Path(__file__).resolve().parents[1] / "scripts" / "sb3_ppo.py"
    run = subprocess.run([sys.executable, "-W", "error::UserWarning", str(script), "--root",
                          str(tiny_root), "--profile", "tiny", "--steps", "2048",
                          "--time-budget", "100"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["steps"] >= 2048
    assert result["episodes"] >= 20  # T = 100: the episodes ran to their truncation
    assert result["policy"] == "MultiInputActorCriticPolicy"
    assert result["observation_keys"] == ["depth", "echo", "map", "pose", "rgb",
                                          "samples_left", "time_left"]


def test_regression_frontier_map_dilated_incrementally_equals_the_whole_map(tiny_data, tables):
    """The frontier agent re-dilated its whole 576 x 576 map every step (26 ms of a 40 ms
    step on the cpu scenes); it now re-dilates only the window around newly seen obstacles.
    The kept map must equal a full dilation at every step of an episode."""
    from scipy import ndimage

    env = ActiveAcousticSamplingEnv(scenes=tiny_data["test"], profile="tiny",
                                    tables=tables["test"], time_budget=40, reward=NO_ACOUSTIC)
    agent = make_agent("frontier", env.config, seed=0)
    obs, info = env.reset(seed=0)
    checked = 0
    for _ in range(40):
        obs, _, _, truncated, info = env.step(agent.act(obs, info))
        m = agent._maps[0]
        full = ndimage.binary_dilation(m.occupied, iterations=agent.clearance)
        assert np.array_equal(m.blocked_cells, full)
        checked += int(m.occupied.any())
        if truncated:
            break
    assert checked > 10  # obstacles were seen, so the check compared something


def test_regression_frontier_block_counts_and_search_equal_the_full_ones(tiny_data, tables):
    """The frontier planner counted every lattice block's explored cells anew and ran scipy's
    breadth-first search over a graph of the whole lattice each step (most of a guided
    training step); it now keeps the counts as cells become known and searches only until
    the first frontier node. At every step of an episode the kept counts equal a recount, and
    on random lattices the search's next node equals the first frontier of scipy's full
    search in discovery order, walked back along its predecessors (so the agent's every move,
    and a guided policy's hint, are unchanged); the windowed dilation equals scipy's."""
    from scipy import ndimage
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order

    from activerir.agents.frontier import _dilate, _first_frontier

    env = ActiveAcousticSamplingEnv(scenes=tiny_data["test"], profile="tiny",
                                    tables=tables["test"], time_budget=40, reward=NO_ACOUSTIC)
    agent = make_agent("frontier", env.config, seed=0)
    obs, info = env.reset(seed=0)
    n, b, p = agent.n_lat, agent.block, agent.pad
    for _ in range(40):
        obs, _, _, truncated, info = env.step(agent.act(obs, info))
        m = agent._maps[0]
        region = m.known[p: p + n * b, p: p + n * b]
        assert np.array_equal(m.known_blocks, region.reshape(n, b, n, b).sum(axis=(1, 3)))
        if truncated:
            break
    assert m.known_blocks.sum() > 100
    rng = np.random.default_rng(0)
    idx = np.arange(n * n).reshape(n, n)
    found = 0
    for trial in range(60):
        density = (0.3, 0.6, 0.9)[trial % 3]
        e_ok, n_ok = rng.random((n, n - 1)) < density, rng.random((n - 1, n)) < density
        front = rng.random((n, n)) < (0.002, 0.02)[trial % 2]
        start = int(rng.integers(n * n))
        front.flat[start] = False
        a = np.concatenate([idx[:, :-1][e_ok], idx[:-1, :][n_ok]])
        bb = np.concatenate([idx[:, 1:][e_ok], idx[1:, :][n_ok]])
        graph = csr_matrix((np.ones(2 * len(a)), (np.concatenate([a, bb]),
                                                  np.concatenate([bb, a]))), shape=(n * n,) * 2)
        order, pred = breadth_first_order(graph, start, directed=False,
                                          return_predecessors=True)
        targets = [v for v in order if front.flat[v]]
        want = None
        if targets:
            want = int(targets[0])
            while pred[want] != start:
                want = int(pred[want])
        assert _first_frontier(e_ok, n_ok, front, start) == want, trial
        found += want is not None
    assert 10 < found < 60  # both outcomes (a frontier reached, none reachable) were compared
    for shape, steps in (((30, 40), 2), ((5, 3), 3), ((12, 12), 1), ((8, 9), 0)):
        grid = rng.random(shape) < 0.05
        assert np.array_equal(_dilate(grid, steps), ndimage.binary_dilation(
            grid, iterations=steps) if steps else grid), (shape, steps)
