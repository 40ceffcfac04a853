"""The ActiveRIR policy and its PPO core: advantages, recurrence, learning, DD-PPO, training runs
that resume and reproduce, and the trained policy as a rollout agent."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from activerir.io import StaleFileError
from activerir.models.policy import ActiveRIRPolicy, PolicyConfig, load_policy, save_policy
from activerir.training.distributed import (
    DistInfo,
    cleanup,
    free_port,
    init_distributed,
    set_local_rank_env,
)
from activerir.training.policy import TrainPolicyArgs, train_policy
from activerir.training.ppo import PPOConfig, RolloutBuffer, compute_gae, ppo_update

SPEC = (2, 16, 9)  # a small echo spectrogram: the network pools whatever size it gets
SPACE = {"rgb": ((24, 24, 3), np.uint8), "map": ((16, 16, 4), np.uint8),
         "echo": (SPEC, np.float32), "pose": ((4,), np.float32),
         "time_left": ((1,), np.float32), "samples_left": ((1,), np.float32)}


def tiny_policy(seed: int = 0) -> ActiveRIRPolicy:
    torch.manual_seed(seed)
    return ActiveRIRPolicy(PolicyConfig.preset_config("tiny"))


def random_obs(g: torch.Generator, *lead: int) -> dict[str, torch.Tensor]:
    obs = {
        "rgb": torch.randint(0, 256, (*lead, 24, 24, 3), generator=g, dtype=torch.uint8),
        "map": torch.randint(0, 2, (*lead, 16, 16, 4), generator=g, dtype=torch.uint8) * 255,
        "echo": torch.randn(*lead, *SPEC, generator=g) - 4.0,
        "pose": torch.randn(*lead, 4, generator=g),
        "time_left": torch.rand(*lead, 1, generator=g) * 0.9,
        "samples_left": torch.rand(*lead, 1, generator=g),
    }
    skipped = torch.rand(*lead, generator=g) < 0.5  # no echo heard at half the steps
    obs["echo"][skipped] = 0.0
    return obs


def synthetic_buffer(steps: int, envs: int, policy: ActiveRIRPolicy, seed: int,
                     good_action: int = 3) -> RolloutBuffer:
    """A rollout of random observations whose actions came from ``policy``; an action earns
    reward 1 when it is ``good_action``; every step ends its episode."""
    g = torch.Generator().manual_seed(seed)
    buf = RolloutBuffer(steps, envs, SPACE, policy.config.hidden)
    buf.obs = random_obs(g, steps, envs)
    buf.starts[:] = True
    with torch.no_grad():
        logits, values, _ = policy(buf.obs, buf.state0, buf.starts)
    buf.actions = torch.multinomial(torch.softmax(logits, -1).reshape(-1, 6), 1,
                                    generator=g).view(steps, envs)
    buf.logp = torch.log_softmax(logits, -1).gather(-1, buf.actions[..., None])[..., 0]
    buf.values = values
    buf.rewards = (buf.actions == good_action).float() * 100.0  # x reward_scale 0.01 = 1
    buf.dones[:] = True
    buf.valid[:] = True
    return buf


# ------------------------------------------------------------------------------ PPO core
def test_gae_by_hand() -> None:
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.full((3, 1), 0.5)
    dones = torch.tensor([[False], [True], [False]])
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([1.0]), gamma=0.9, lam=0.8)
    # t=2 bootstraps from last_value; t=1 ends its episode; t=0 chains into t=1
    expected = torch.tensor([[0.95 + 0.9 * 0.8 * 1.5], [1.5], [3.0 + 0.9 - 0.5]])
    assert torch.allclose(adv, expected)
    assert torch.allclose(ret, expected + 0.5)


def test_undiscounted_return_of_an_error_drop_does_not_depend_on_when_it_is_taken() -> None:
    """The acoustic reward is the error's drop; with gamma 1 (and lambda 1) the return at the
    start is the whole drop, the same for early and late samples; with the default 0.99 the
    early episode's is larger, so PPO is paid for sampling early, not for a lower final error."""
    steps = 150
    early, late = torch.zeros(steps, 1), torch.zeros(steps, 1)
    early[[2, 5]] = torch.tensor([[3.0], [1.0]])  # the same two drops, early or late
    late[[140, 145]] = torch.tensor([[3.0], [1.0]])
    dones = torch.zeros(steps, 1, dtype=torch.bool)
    dones[-1] = True
    zero = torch.zeros(steps, 1)

    def start_return(rewards: torch.Tensor, gamma: float) -> float:
        return float(compute_gae(rewards, zero, dones, torch.zeros(1), gamma, 1.0)[1][0, 0])

    assert start_return(early, 1.0) == pytest.approx(start_return(late, 1.0)) == \
        pytest.approx(4.0)
    assert start_return(early, PPOConfig().gamma) > 3 * start_return(late, PPOConfig().gamma)


@pytest.mark.parametrize("bad", [{"gamma": 0.0}, {"gamma": 1.01}, {"gae_lambda": -0.1},
                                 {"gae_lambda": 1.5}])
def test_ppo_config_refuses_a_discount_or_lambda_out_of_range(bad: dict) -> None:
    with pytest.raises(ValueError, match="gamma"):
        PPOConfig(**bad)


def _gae_by_definition(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
                       last_value: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """A_t = sum_k (gamma lam)^k delta_{t+k} over the rest of t's episode (Schulman et al.,
    2016, eq. 16), as an explicit sum: independent of compute_gae's backward recursion."""
    steps, envs = rewards.shape
    nxt = torch.cat([values[1:], last_value[None]])
    delta = rewards + gamma * nxt * (~dones) - values
    adv = torch.zeros(steps, envs, dtype=torch.float64)
    for b in range(envs):
        for t in range(steps):
            w = 1.0
            for u in range(t, steps):
                adv[t, b] += w * float(delta[u, b])
                if dones[u, b]:
                    break
                w *= gamma * lam
    return adv


def test_regression_ppo_update_uses_its_configs_gae_lambda_and_gamma() -> None:
    """``ppo_update`` calling ``compute_gae`` with a lambda other than its config's passed
    every test (the GAE test calls ``compute_gae`` directly, and the synthetic rollouts end an
    episode at every step, where lambda does not matter): issue 23. Here episodes run for
    several steps, and the update's logged value loss, 0.5 mean (V - R)^2 before its only
    optimizer step, must be the one of the returns R = A + V that the config's gamma and
    lambda give."""
    policy = tiny_policy(4)
    steps, envs = 8, 4
    buf = synthetic_buffer(steps, envs, policy, seed=7)
    g = torch.Generator().manual_seed(8)
    buf.rewards = torch.randn(steps, envs, generator=g) * 3.0
    buf.dones[:] = False
    buf.dones[3, 1] = buf.dones[5, 2] = True  # two episodes end inside the rollout
    last_value = torch.randn(envs, generator=g)
    cfg = PPOConfig(rollout_steps=steps, epochs=1, minibatches=1, reward_scale=1.0,
                    gamma=0.9, gae_lambda=0.5)
    with torch.no_grad():
        _, values, _ = policy(buf.obs, buf.state0, buf.starts)

    def value_loss(gamma: float, lam: float) -> float:
        adv = _gae_by_definition(buf.rewards, buf.values, buf.dones, last_value, gamma, lam)
        ret = adv + buf.values.double()
        return float(0.5 * ((values.double() - ret) ** 2).mean())

    expected = value_loss(cfg.gamma, cfg.gae_lambda)
    # the check can fail: another lambda (the default's, gamma's, 1) or gamma moves the loss
    # by at least 2% (3.5% to 60% here), far beyond the float32 tolerance of 1e-4 below
    for gamma, lam in ((0.9, 0.95), (0.9, 0.9), (0.9, 1.0), (0.99, 0.5)):
        assert abs(value_loss(gamma, lam) - expected) > 0.02 * expected, (gamma, lam)
    opt = torch.optim.SGD(policy.parameters(), lr=0.0)
    stats = ppo_update(policy, opt, buf, last_value, cfg, DistInfo())
    assert stats["losses/value"] == pytest.approx(expected, rel=1e-4)


def test_recurrence_blocks_equal_single_steps_and_starts_reset_the_state() -> None:
    policy = tiny_policy().eval()
    g = torch.Generator().manual_seed(1)
    steps, envs = 7, 3
    obs = random_obs(g, steps, envs)
    starts = torch.zeros(steps, envs, dtype=torch.bool)
    starts[0] = True
    starts[4, 1] = True  # env 1 starts a new episode at step 4
    state0 = torch.randn(envs, policy.config.hidden, generator=g)
    with torch.no_grad():
        logits, values, last = policy(obs, state0, starts)
        state = state0
        for t in range(steps):
            lt, vt, state = policy({k: v[t:t + 1] for k, v in obs.items()}, state,
                                   starts[t:t + 1])
            assert torch.allclose(lt[0], logits[t], atol=1e-5)
            assert torch.allclose(vt[0], values[t], atol=1e-5)
        assert torch.allclose(state, last, atol=1e-5)
        # from step 4 on, env 1 is a new episode: what came before cannot matter
        other = {k: v.clone() for k, v in obs.items()}
        other["rgb"][:4] = 255 - other["rgb"][:4]
        logits2, _, _ = policy(other, torch.randn(envs, policy.config.hidden), starts)
    assert torch.allclose(logits2[4:, 1], logits[4:, 1], atol=1e-5)
    assert not torch.allclose(logits2[4:, 0], logits[4:, 0], atol=1e-5)


def test_ppo_update_makes_the_rewarded_action_more_likely() -> None:
    policy = tiny_policy(2)
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    cfg = PPOConfig(rollout_steps=8, epochs=4, minibatches=2, entropy_coef=0.0)
    g = torch.Generator().manual_seed(5)
    probe = random_obs(g, 1, 16)
    starts = torch.ones(1, 16, dtype=torch.bool)

    def p_good() -> float:
        with torch.no_grad():
            logits, _, _ = policy(probe, policy.initial_state(16), starts)
        return float(torch.softmax(logits, -1)[..., 3].mean())

    before = p_good()
    for i in range(5):
        buf = synthetic_buffer(8, 8, policy, seed=10 + i)
        stats = ppo_update(policy, opt, buf, torch.zeros(8), cfg, DistInfo())
    assert {"losses/policy", "losses/value", "losses/entropy", "losses/approx_kl"} <= set(stats)
    assert before < 0.25 and p_good() > before + 0.2, (before, p_good())


def test_invalid_steps_do_not_move_the_policy() -> None:
    """The autoreset step (action ignored, reward 0) must not be learned from."""
    policy = tiny_policy(3)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    buf = synthetic_buffer(4, 2, policy, seed=1)
    buf.valid[:] = False
    opt = torch.optim.SGD(policy.parameters(), lr=1.0)
    ppo_update(policy, opt, buf, torch.zeros(2), PPOConfig(rollout_steps=4), DistInfo())
    assert all(torch.equal(before[k], v) for k, v in policy.state_dict().items())


# ------------------------------------------------------------------------------ DD-PPO
WORLD = 2


def _ddppo_buffer() -> tuple[ActiveRIRPolicy, RolloutBuffer]:
    policy = tiny_policy(4)
    buf = synthetic_buffer(5, 4, policy, seed=21)
    buf.valid[1, 0] = buf.valid[3, 3] = False  # one invalid step in each rank's half
    return policy, buf


def _half(buf: RolloutBuffer, cols: slice) -> RolloutBuffer:
    out = RolloutBuffer(buf.steps, 2, SPACE, buf.state0.shape[1])
    for name in ("actions", "logp", "values", "rewards", "dones", "starts", "valid"):
        setattr(out, name, getattr(buf, name)[:, cols].clone())
    out.obs = {k: v[:, cols].clone() for k, v in buf.obs.items()}
    out.state0 = buf.state0[cols].clone()
    return out


CFG = PPOConfig(rollout_steps=5, epochs=1, minibatches=1, max_grad_norm=1e6)


def _ddppo_worker(rank: int, port: int, out: str) -> None:
    torch.set_num_threads(1)
    set_local_rank_env(rank, WORLD, port)
    info = init_distributed("gloo")
    try:
        policy, buf = _ddppo_buffer()
        mine = _half(buf, slice(2 * rank, 2 * rank + 2))
        opt = torch.optim.SGD(policy.parameters(), lr=0.1)
        ppo_update(policy, opt, mine, torch.zeros(2), CFG, info)
        torch.save(policy.state_dict(), f"{out}.{rank}")
    finally:
        cleanup(info)


def test_two_process_ddppo_update_equals_one_process_on_all_environments(tmp_path: Path
                                                                          ) -> None:
    torch.set_num_threads(1)
    policy, buf = _ddppo_buffer()
    opt = torch.optim.SGD(policy.parameters(), lr=0.1)
    ppo_update(policy, opt, buf, torch.zeros(4), CFG, DistInfo())
    out = str(tmp_path / "ddppo.pt")
    mp.spawn(_ddppo_worker, args=(free_port(), out), nprocs=WORLD, join=True)
    for rank in range(WORLD):
        dist_state = torch.load(f"{out}.{rank}", weights_only=True)
        for k, v in policy.state_dict().items():
            assert torch.allclose(v, dist_state[k], atol=1e-5), (rank, k)


# ------------------------------------------------------------------------------ training runs
@pytest.fixture(scope="module")
def policy_run(tiny_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("policy")
    args = TrainPolicyArgs(preset="tiny", model="nearest", profile="tiny", root=str(tiny_root),
                           out=str(out), updates=2, num_envs=2, rollout_steps=8,
                           time_budget=10, sample_budget=3, val_every=1, val_episodes=2,
                           val_split="test", threads=1, progress=False, seed=5)
    return args, out, train_policy(args)


def test_training_writes_checkpoints_config_and_validation(policy_run) -> None:
    args, out, res = policy_run
    assert res["update"] == 2 and not res["stopped_early"]
    assert [h["update"] for h in res["history"]] == [0, 1, 2]  # 0: the initial policy
    assert all(0 < h["val_final_error"] < 1 and h["val_samples"] <= 3 for h in res["history"])
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env"]["sample_budget"] == 3 and cfg["reward_model"] == "NearestEchoModel"
    assert (out / "best.pt").exists() and (out / "last.pt").exists()
    _, raw = load_policy(out / "last.pt")
    assert raw["extra"]["update"] == 2


def test_seeded_runs_agree_and_resume_continues(policy_run, tmp_path) -> None:
    args, out, _ = policy_run
    again = replace(args, out=str(tmp_path / "again"), val_episodes=0)
    train_policy(again)
    a, _ = load_policy(out / "last.pt")
    b, _ = load_policy(tmp_path / "again" / "last.pt")
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())
    more = train_policy(replace(again, updates=3, resume=True))
    assert more["update"] == 3
    c, _ = load_policy(tmp_path / "again" / "last.pt")
    assert not all(torch.equal(v, c.state_dict()[k]) for k, v in b.state_dict().items())


def test_trained_policy_runs_as_a_rollout_agent(policy_run, tiny_root, tmp_path) -> None:
    from activerir.agents import make_agent
    from activerir.agents.rollout import run_rollouts
    from activerir.env.environment import ActiveAcousticSamplingEnv

    _, out, _ = policy_run
    ckpt = str(out / "best.pt")
    table = run_rollouts(ckpt, "test", 2, tmp_path / "roll", profile="tiny",
                         data_root=tiny_root, time_budget=10, sample_budget=3, pictures=False)
    from activerir.agents.rollout import agent_label

    label = agent_label(ckpt)
    assert label.startswith("policy") and out.name in label and label in table
    summary = json.loads((tmp_path / "roll" / label / "summary.json").read_text())
    assert len(summary["episodes"]) == 2 and summary["mean_final_error"] > 0
    # single and batched calls of the same seeded agent agree
    env = ActiveAcousticSamplingEnv("test", "tiny", data_root=tiny_root, time_budget=10)
    obs, _ = env.reset(seed=0)
    single = make_agent(ckpt, env.config, seed=1)
    batched = make_agent(ckpt, env.config, seed=1)
    a1 = single.act(obs)
    a2 = batched.act({k: np.asarray(v)[None] for k, v in obs.items()})
    assert isinstance(a1, int) and a2.shape == (1,) and a1 == int(a2[0])


def test_bad_input(tiny_root, tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown reward 'acoustic'.*activerir, coverage"):
        TrainPolicyArgs(reward="acoustic").env_config()
    with pytest.raises(ValueError, match="unknown policy preset"):
        PolicyConfig.preset_config("huge")
    path = tmp_path / "p.pt"
    save_policy(path, tiny_policy(), {"update": 0})
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(StaleFileError):
        load_policy(path)
    from activerir.models import FSRIR, FSRIRConfig, save_checkpoint

    save_checkpoint(tmp_path / "renderer.pt", FSRIR(FSRIRConfig.preset_config("tiny")))
    with pytest.raises(StaleFileError, match="expected an 'activerir-policy-checkpoint'"):
        load_policy(tmp_path / "renderer.pt")
    with pytest.raises(ValueError, match="no such renderer"):
        train_policy(TrainPolicyArgs(preset="tiny", profile="tiny", root=str(tiny_root),
                                     model=str(tmp_path / "missing.pt"), progress=False,
                                     out=str(tmp_path / "bad")))


def test_policy_benchmark_reports_rates(tiny_root, monkeypatch) -> None:
    from activerir.training.bench import bench_policy

    monkeypatch.setenv("ACTIVERIR_DATA_ROOT", str(tiny_root))
    monkeypatch.setenv("ACTIVERIR_DATA_PROFILE", "tiny")
    r = bench_policy(preset="tiny-fast", num_envs=2, steps=4, threads=1)
    assert r["rollout_steps_per_s_nearest"] > 0 and r["update_ms"] > 0
    assert r["train_steps_per_s"] > 0 and r["matmul512_ms"] > 0
    assert r["train_reward_model"] == "fsrir"  # the committed weights are in the repo
    prof = r["profile"]
    assert set(prof) == {"policy_ms_per_step", "renderer_ms_per_step", "env_ms_per_step",
                         "renderer_calls_per_step", "renderer_ms_per_call",
                         "update_ms_per_step"}
    assert prof["renderer_calls_per_step"] > 0 and prof["renderer_ms_per_step"] > 0
    # two DD-PPO processes (gloo), one thread each, beside one process in the same run
    two = bench_policy(preset="tiny-fast", num_envs=2, steps=4, threads=2, procs=2)
    assert two["procs"] == 2 and two["threads_per_process"] == 1 and two["num_envs_total"] == 4
    assert len(two["per_process_train_steps_per_s"]) == 2
    assert two["train_steps_per_s"] > 0 and two["one_process"]["train_steps_per_s"] > 0
    assert two["train_steps_per_s"] >= min(two["per_process_train_steps_per_s"]) * 2 * 0.99
    # the committed level corrector as the reward renderer: its base's encoders are the
    # frozen features', and the rewards are the corrector's
    lv = bench_policy(preset="tiny-fast", num_envs=2, steps=4, threads=1,
                      reward_weights="level-cpu.pt")
    assert lv["reward_model"] == "LevelCorrectedModel" and r["reward_model"] == "FSRIRModel"
    assert lv["reward_preset"] == r["reward_preset"]
    assert lv["profile"]["renderer_calls_per_step"] > 0
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        bench_policy(preset="tiny-fast", num_envs=2, steps=4, threads=1,
                     reward_weights="missing-renderer.pt")
    with pytest.raises(ValueError, match="procs=0"):
        bench_policy(procs=0)
    with pytest.raises(ValueError, match="threads=1 for procs=2"):
        bench_policy(procs=2, threads=1)


def test_publish_policy_writes_weights_and_a_card(policy_run, tiny_root, tmp_path) -> None:
    from activerir.evaluation.agents_eval import EvalAgentsArgs, evaluate_agents
    from activerir.evaluation.weights import PublishPolicyArgs, publish_policy
    from activerir.io import write_json_atomic

    _, out, _ = policy_run
    ckpt = str(out / "best.pt")
    rep = evaluate_agents(EvalAgentsArgs(agents=f"random,{ckpt}", profile="tiny",
                                         root=str(tiny_root), model="nearest",
                                         episodes_per_scene=1, time_budget=10,
                                         sample_budget=3), progress=False)
    write_json_atomic(tmp_path / "agents.json", rep)
    card = publish_policy(PublishPolicyArgs(checkpoint=ckpt, eval_json=str(tmp_path /
                                                                           "agents.json"),
                                            out=str(tmp_path / "w" / "policy-tiny.pt")))
    from activerir.agents.rollout import agent_label

    assert set(card["evaluation"]["scores"]) == {"random", agent_label(ckpt)}
    assert "(this policy)" in (tmp_path / "w" / "policy-tiny.card.md").read_text()
    # best.pt may be the initial policy (validated at update 0): its compute is what it holds
    held = torch.load(ckpt, weights_only=False)["extra"]["totals"]
    assert card["compute"]["runs"] == 1 and card["compute"]["steps"] == held["steps"]
    assert "total compute:" in (tmp_path / "w" / "policy-tiny.card.md").read_text()
    policy, raw = load_policy(tmp_path / "w" / "policy-tiny.pt")
    assert raw["optimizer"] is None and policy.config.preset == "tiny"
    assert card["best_val_final_error"] == raw["extra"]["best_val"] < 1
    # a run without validation (--val-episodes 0) keeps an infinite best: not in the card
    unvalidated = tmp_path / "noval" / "last.pt"
    unvalidated.parent.mkdir()
    saved = torch.load(out / "last.pt", weights_only=False)
    saved["extra"]["best_val"] = float("inf")
    torch.save(saved, unvalidated)
    rep = evaluate_agents(EvalAgentsArgs(agents=str(unvalidated), profile="tiny",
                                         root=str(tiny_root), model="nearest",
                                         episodes_per_scene=1, time_budget=10,
                                         sample_budget=3), progress=False)
    write_json_atomic(tmp_path / "noval.json", rep)
    card = publish_policy(PublishPolicyArgs(checkpoint=str(unvalidated),
                                            eval_json=str(tmp_path / "noval.json"),
                                            out=str(tmp_path / "w3" / "p.pt")))
    assert card["best_val_final_error"] is None
    assert "Infinity" not in (tmp_path / "w3" / "p.card.json").read_text()
    assert "no validation run" in (tmp_path / "w3" / "p.card.md").read_text()
    other = tmp_path / "other.pt"  # a policy the report did not evaluate
    other.write_bytes((out / "last.pt").read_bytes())
    with pytest.raises(ValueError, match="has no episodes of policy-other"):
        publish_policy(PublishPolicyArgs(checkpoint=str(other),
                                         eval_json=str(tmp_path / "agents.json"),
                                         out=str(tmp_path / "w2" / "p.pt")))


def test_card_compute_adds_up_every_warm_started_run() -> None:
    from activerir.evaluation.weights import _compute_line

    first = {"steps": 1000, "wall_s": 3600.0, "runs": 1}
    second = {"steps": 200, "wall_s": 360.0, "runs": 2,
              "init_from": {"checkpoint": "a.pt", **first}}
    third = {"steps": 30, "wall_s": 36.0, "runs": 1,
             "init_from": {"checkpoint": "b.pt", **second}}
    line = _compute_line(third)
    assert line.startswith("- total compute: 30 environment steps, 0.01 h wall over 1 run(s)")
    assert "`b.pt` (200 steps" in line and "`a.pt` (1,000 steps" in line
    assert "with them 1,230 steps, 1.11 h over 4 runs" in line
    assert "warm start" not in _compute_line(first)


def test_agent_labels_name_policies_by_run_or_file() -> None:
    from activerir.agents.rollout import agent_label

    assert agent_label("random") == "random"
    assert agent_label("runs/policy-activerir/best.pt") == "policy-activerir"
    assert agent_label("runs/exp3/last.pt") == "policy-exp3"
    # Table II's rows keep their weights at the budget as final.pt, one folder a reward
    assert agent_label("checkpoints/table2/coverage/final.pt") == "policy-coverage"
    assert agent_label("assets/weights/policy-cpu.pt") == "policy-cpu"
    assert agent_label("my_agent.pt") == "policy-my_agent"


def test_checkpoints_of_one_run_get_labels_apart_and_true_clashes_are_refused() -> None:
    from activerir.agents.rollout import agent_labels

    labels = agent_labels(["frontier", "runs/guided/best.pt", "runs/guided/last.pt",
                           "runs/other/last.pt"])
    assert labels == {"frontier": "frontier", "runs/guided/best.pt": "policy-guided-best",
                      "runs/guided/last.pt": "policy-guided-last",
                      "runs/other/last.pt": "policy-other"}
    with pytest.raises(ValueError, match="both be reported as 'policy-guided-last'"):
        agent_labels(["a/guided/last.pt", "b/guided/last.pt"])


def test_frozen_features_read_a_lite_renderers_pooled_inputs():
    from activerir.models.fsrir import FSRIR, FSRIRConfig, echo_input

    lite = FSRIR(FSRIRConfig.preset_config("cpu-lite")).eval()
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny-fast"))
    with pytest.raises(ValueError, match="frozen_preset to 'cpu-lite'"):
        policy.load_frozen_encoders(lite)  # trained on pooled echoes, fed full ones: refused
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny-fast", frozen_preset="cpu-lite"))
    policy.load_frozen_encoders(lite)
    echo = np.random.default_rng(0).normal(-6, 1, (3, *lite.config.spec_shape)).astype(np.float32)
    with torch.no_grad():
        want = lite.echo_enc(echo_input(lite.config, torch.as_tensor(echo)))
        unpooled = lite.echo_enc(torch.as_tensor(echo))
    got = policy.frozen.echoes(echo)
    assert torch.allclose(got, want, atol=1e-5)
    assert not torch.allclose(got, unpooled, atol=1e-3)


def test_pooled_map_inputs_give_the_crops_outputs_and_a_small_buffer(tiny_root) -> None:
    """A ``pooled`` map encoder's policy pools the crop once in ``inputs``: its rollout buffer
    holds (4, G, G) floats instead of the (S, S, 4) crop, and its features are those of the
    network reading the crop itself; the spread schedule, which reads the crop, keeps it."""
    from activerir.env.config import EnvConfig
    from activerir.env.environment import load_scenes, observation_space
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv

    cfg = EnvConfig(time_budget=6, sample_budget=2, reward=replace(EnvConfig().reward,
                                                                    acoustic=0.0))
    tables = build_env_tables(load_scenes("train", "tiny", tiny_root, None), cfg)
    env = ActiveAcousticSamplingVectorEnv(3, config=cfg, tables=tables)
    obs, _ = env.reset(seed=1)
    for _ in range(3):  # a map with something on it
        obs, *_ = env.step(np.array([0, 1, 2]))
    torch.manual_seed(0)
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny", map_encoder="pooled"))
    assert policy.config.pools_map_input and "map" not in policy.config.input_keys
    space = policy.input_space(observation_space(tables, cfg))
    grid = policy.config.map_grid
    assert space["map_pooled"] == ((4, grid, grid), np.dtype(np.float32))
    x = policy.inputs(obs)
    crop = {**{k: v for k, v in x.items() if k != "map_pooled"},
            "map": torch.as_tensor(np.asarray(obs["map"]))}
    assert float(x["map_pooled"].sum()) > 0
    with torch.no_grad():
        assert torch.equal(policy.encode(x), policy.encode(crop))
    buf = RolloutBuffer.for_policy(4, 3, policy, observation_space(tables, cfg))
    assert "map" not in buf.obs and buf.obs["map_pooled"].shape[-3:] == (4, grid, grid)
    spread = PolicyConfig.preset_config("tiny", map_encoder="pooled", sampling="spread")
    assert not spread.pools_map_input and "map" in spread.input_keys
