"""Issue 9: policy training that is fast, resumes exactly and warm-starts by imitation.

Frozen-feature policies, the FS-RIR sub-pixel decoder, resume to the parameters of an
uninterrupted run, the refusals of incompatible checkpoints, behaviour cloning of a teacher,
and every Table II reward config on the real tiny dataset.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from activerir.data.acoustic_model import Queries
from activerir.models.policy import ActiveRIRPolicy, PolicyConfig, load_policy
from activerir.training.policy import REWARDS, TrainPolicyArgs, train_policy


def _args(tiny_root: Path, out: Path, **kw: object) -> TrainPolicyArgs:
    base = dict(preset="tiny-fast", model="nearest", profile="tiny", root=str(tiny_root),
                out=str(out), updates=3, num_envs=2, rollout_steps=4, time_budget=10,
                sample_budget=3, val_every=0, val_episodes=0, threads=1, progress=False,
                seed=3)
    return TrainPolicyArgs(**{**base, **kw})  # type: ignore[arg-type]


def _params(path: Path) -> dict[str, torch.Tensor]:
    policy, _ = load_policy(path)
    return policy.state_dict()


# ------------------------------------------------------------------------------ fast path
def test_subpixel_decoder_equals_the_transposed_convolutions() -> None:
    from activerir.models import FSRIR, FSRIRConfig

    torch.manual_seed(0)
    model = FSRIR(FSRIRConfig.preset_config("cpu")).eval()
    tokens = torch.randn(7, model.config.d_model)
    with torch.enable_grad():
        ref = model.spec_decoder(tokens).detach()  # the transposed convolutions (autograd)
    with torch.no_grad():
        fast = model.spec_decoder(tokens)  # the sub-pixel convolutions
        for m in model.spec_decoder.ups:  # changed weights must not reuse stale ones
            if isinstance(m, torch.nn.ConvTranspose2d):
                m.weight.add_(torch.randn_like(m.weight))  # (GroupNorm: not a scale)
        changed = model.spec_decoder(tokens)
    with torch.enable_grad():
        changed_ref = model.spec_decoder(tokens).detach()
    assert torch.allclose(fast, ref, atol=1e-5)
    assert torch.allclose(changed, changed_ref, atol=1e-5)
    assert not torch.allclose(changed, ref, atol=1e-3)


def test_frozen_features_are_the_renderers_and_stay_frozen(tiny_root, tmp_path) -> None:
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.pretrained import default_weights

    res = train_policy(_args(tiny_root, tmp_path / "run", updates=2))
    assert res["update"] == 2
    policy, _ = load_policy(tmp_path / "run" / "last.pt")
    fsrir = FSRIRModel.load(default_weights()).model  # type: ignore[arg-type]
    assert policy.frozen is not None
    for name, t in fsrir.visual_enc.state_dict().items():
        assert torch.equal(policy.frozen.visual.state_dict()[name], t), name
    for name, t in fsrir.echo_enc.state_dict().items():
        assert torch.equal(policy.frozen.echo.state_dict()[name], t), name
    assert all(p.requires_grad for p in policy.trainable_parameters())
    assert not any(p.requires_grad for p in policy.frozen.parameters())
    # the cached features are the encoders' on the same frame
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    depth = rng.random((3, 32, 32, 1)).astype(np.float32) * 3
    from activerir.models.fsrir import prepare_images, visual_input

    with torch.no_grad():
        fc = policy.frozen.fsrir_config  # the committed renderer's (it pools views as it reads)
        direct = policy.frozen.visual(visual_input(fc, prepare_images(
            rgb, depth[..., 0], fc.image_size, fc.max_depth)))
    assert torch.allclose(policy.frozen.views(rgb, depth), direct, atol=1e-6)
    assert torch.allclose(policy.frozen.views(rgb[::-1], depth[::-1]), direct.flip(0),
                          atol=1e-6)  # from the cache, in the caller's order


def _acts_a_whole_episode(tiny_root: Path, checkpoint: Path) -> None:
    """The checkpoint, through make_agent, acts in a single test environment to its end."""
    from activerir.agents import make_agent
    from activerir.env.environment import ActiveAcousticSamplingEnv

    env = ActiveAcousticSamplingEnv("test", "tiny", data_root=tiny_root, time_budget=10)
    obs, info = env.reset(seed=0)
    agent = make_agent(str(checkpoint), env.config, seed=1)
    trunc = False
    for _ in range(10):
        obs, _, _, trunc, info = env.step(agent.act(obs, info))
    assert trunc


def test_fast_policy_runs_as_a_rollout_agent(tiny_root, tmp_path) -> None:
    train_policy(_args(tiny_root, tmp_path / "run", updates=1))
    _acts_a_whole_episode(tiny_root, tmp_path / "run" / "last.pt")


# ------------------------------------------------------------------------------ resume
def test_resume_continues_to_the_uninterrupted_runs_parameters(tiny_root, tmp_path) -> None:
    """3 updates in one run against 1 + 2 in two: equal parameters, so a trainer that drops
    the optimizer, the RNG or the episodes (restarts them) on --resume fails. Updates of 4
    steps with T = 10 stop mid-episode."""
    full = tmp_path / "full"
    # deferred rewards: an episode's error chain must also survive the checkpoint
    train_policy(_args(tiny_root, full, updates=3, defer_rewards=True))
    split = tmp_path / "split"
    first = train_policy(_args(tiny_root, split, updates=1, defer_rewards=True))
    assert first["totals"]["steps"] == 8 and first["totals"]["runs"] == 1
    snapshot = _params(split / "last.pt")
    done = train_policy(_args(tiny_root, split, updates=3, resume=True, defer_rewards=True))
    assert done["update"] == 3
    assert done["totals"]["steps"] == 24 and done["totals"]["runs"] == 2
    assert done["totals"]["wall_s"] > first["totals"]["wall_s"]
    a, b = _params(full / "last.pt"), _params(split / "last.pt")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a), \
        max(float((a[k] - b[k]).abs().max()) for k in a)
    assert not all(torch.equal(snapshot[k], b[k]) for k in a)  # it did train on
    assert (split / "last.pt").stat().st_size <= 10 * 2**20
    # --resume-from a copy elsewhere continues the same way
    other = tmp_path / "other"
    other.mkdir()
    (other / "from.pt").write_bytes((full / "last.pt").read_bytes())
    more = train_policy(_args(tiny_root, other, updates=4, resume_from=str(other / "from.pt"),
                              defer_rewards=True))
    assert more["update"] == 4 and more["totals"]["runs"] == 2


def test_guided_run_resumed_in_another_process_equals_an_uninterrupted_one(tiny_root, tmp_path
                                                                          ) -> None:
    """The guided design (a frontier planner's hint in the observations): 3 updates in one run
    against 1 here and 2 more in a new process, resumed from a copy of the state elsewhere
    (what is committed when work stops): the same parameters, so the planner's maps, its
    generator and the last hint travel with the checkpoint. The learning curves go on across
    the stop, against the total environment steps, and are written as JSON and PNG."""
    import json
    import subprocess
    import sys

    from activerir.training.curves import CURVE_JSON, CURVE_PNG, load_curves

    kw = dict(preset="tiny-guided", val_every=1, val_episodes=2, num_val_scenes=1)
    full = tmp_path / "full"
    train_policy(_args(tiny_root, full, updates=3, **kw))
    split = tmp_path / "split"
    train_policy(_args(tiny_root, split, updates=1, **kw))
    committed = tmp_path / "committed" / "state.pt"
    committed.parent.mkdir()
    committed.write_bytes((split / "last.pt").read_bytes())
    (split / "last.pt").unlink()  # nothing of the first run's folder but its curves is used
    args = _args(tiny_root, split, updates=3, resume_from=str(committed), **kw)
    cmd = [sys.executable, "-m", "activerir.cli", "train-policy"]
    for name, value in vars(args).items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            cmd.append(flag if value else "--no-" + name.replace("_", "-"))
        elif value is not None and value != "":
            cmd += [flag, str(value)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["update"] == 3 and result["totals"]["runs"] == 2
    a, b = _params(full / "last.pt"), _params(split / "last.pt")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a), \
        max(float((a[k] - b[k]).abs().max()) for k in a)
    one, two = load_curves(full / CURVE_JSON), load_curves(split / CURVE_JSON)
    # the curve starts at the initial policy (step 0) and goes on across the stop
    assert [r["steps"] for r in one["val"]] == [r["steps"] for r in two["val"]] == [0, 8, 16, 24]
    np.testing.assert_allclose([r["val_final_error"] for r in one["val"]],
                               [r["val_final_error"] for r in two["val"]], rtol=1e-6)
    assert (split / CURVE_PNG).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    card = (split / "RUN.md").read_text()  # every run's command, and the compute added up
    import re

    runs = re.findall(r"^\d+\. `activerir train-policy.*`$", card, re.M)
    assert len(runs) == 2 and "--resume-from" in runs[1] and "--resume-from" not in runs[0]
    assert "24 environment steps" in card and "over 2 run(s)" in card


def test_learning_curve_files_refuse_what_is_not_one(tmp_path) -> None:
    from activerir.training.curves import curve_record, load_curves, plot_curves

    with pytest.raises(ValueError, match="without its environment steps"):
        curve_record([{"val_final_error": 1.0}], [], {})
    bad = tmp_path / "curve.json"
    bad.write_text('{"format_version": 0}')
    with pytest.raises(ValueError, match="format 0"):
        load_curves(bad)
    bad.write_text("not json")
    with pytest.raises(ValueError, match="not a readable"):
        load_curves(bad)
    rec = curve_record([{"steps": 10, "val_final_error": 5e-3, "val_return": 1.0}],
                       [{"steps": 5, "return": 0.5}], {})
    assert plot_curves({"a": rec, "b": rec}, tmp_path / "two.png").stat().st_size > 1000


def test_resume_refuses_another_preset_reward_renderer_or_observation_space(
        tiny_root, tmp_path) -> None:
    run = tmp_path / "run"
    train_policy(_args(tiny_root, run, updates=1))
    with pytest.raises(ValueError, match="policy preset: checkpoint 'tiny-fast', this run "
                                         "'tiny'"):
        train_policy(_args(tiny_root, run, preset="tiny", resume=True))
    with pytest.raises(ValueError, match="reward: checkpoint 'activerir', this run "
                                         "'exploration'"):
        train_policy(_args(tiny_root, run, reward="exploration", resume=True))
    with pytest.raises(ValueError, match="observation space: .*sample_budget: checkpoint 3, "
                                         "this run 4"):
        train_policy(_args(tiny_root, run, sample_budget=4, resume=True))
    with pytest.raises(ValueError, match="teacher: checkpoint '', this run 'frontier'"):
        train_policy(_args(tiny_root, run, imitate="frontier", resume=True))
    # the reward's renderer by its weights: `default` is whatever is committed at the time
    from activerir.models.acoustic import renderer_digest

    assert "Reward renderer: `nearest`" in (run / "RUN.md").read_text()
    with pytest.raises(ValueError, match="reward renderer .*: checkpoint 'nearest', this run "
                                         f"'{renderer_digest('fsrir')}'"):
        train_policy(_args(tiny_root, run, model="fsrir", resume=True))


def test_resume_ignores_the_pose_estimate_only_without_pose_noise() -> None:
    """A run recorded with the raw reading as its estimate and no noise (every run before the
    lattice estimate was the default) resumes under the new default; with noise on, the
    estimate shapes the observations and another one is refused."""
    from dataclasses import asdict

    from activerir.env.config import EnvConfig, PoseNoise
    from activerir.training.resume import check_resume, observation_signature

    def run(noise: PoseNoise, estimate: str) -> dict:
        sig = observation_signature(asdict(EnvConfig(pose_noise=noise, pose_estimate=estimate)),
                                    {"pose": ((4,), "float32")})
        return {"observation": sig}

    old = run(PoseNoise(), "reading")
    old["observation"]["pose_estimate"] = "reading"  # as recorded before 2026-12-24
    check_resume("last.pt", old, run(PoseNoise(), "lattice"))
    noisy = PoseNoise.default_noisy()
    check_resume("last.pt", run(noisy, "lattice"), run(noisy, "lattice"))
    with pytest.raises(ValueError, match="pose_estimate: checkpoint 'reading', this run "
                                         "'lattice'"):
        check_resume("last.pt", run(noisy, "reading"), run(noisy, "lattice"))


# ------------------------------------------------------------------------------ rollouts
def test_regression_rollout_across_autoresets_ends_episodes_on_their_last_step(tiny_root
                                                                             ) -> None:
    """The bug this pins: ``collect_rollout`` marking an episode's end one step late (on the
    autoreset step instead of the step that truncated it) went unseen: no test collected a
    rollout across an autoreset. With T = 3 in a rollout of 9 steps, each environment runs
    episode 1 on steps 0-2 (truncated at 2), the vector env's autoreset on step 3 (its action
    ignored: invalid, no reward, an end too so GAE does not chain across it), episode 2 on
    steps 4-6 and episode 3 from step 8; the policy sees each start on its first step."""
    from activerir.env.config import EnvConfig
    from activerir.env.environment import load_scenes
    from activerir.env.models import NearestEchoModel
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.training.ppo import RolloutBuffer, collect_rollout

    cfg = EnvConfig(time_budget=3, sample_budget=2)
    scenes = load_scenes("train", "tiny", tiny_root, None)
    env = ActiveAcousticSamplingVectorEnv(
        2, config=cfg, acoustic_model=NearestEchoModel(spec_profile=scenes[0].spec_profile),
        tables=build_env_tables(scenes, cfg))
    torch.manual_seed(0)
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny"))
    buf = RolloutBuffer.for_policy(9, 2, policy, env.single_observation_space)
    obs, _ = env.reset(seed=0)
    truncated: list[np.ndarray] = []
    obs, _, pending = collect_rollout(
        env, policy, buf, obs, policy.initial_state(2), np.zeros(2, bool),
        torch.Generator().manual_seed(0),
        on_step=lambda rew, valid, trunc, infos: truncated.append(trunc.copy()))

    def column(flags: list[int]) -> torch.Tensor:
        return torch.tensor(flags, dtype=torch.bool)[:, None].expand(-1, 2)

    assert np.array_equal(np.array(truncated), column([0, 0, 1, 0, 0, 0, 1, 0, 0]).numpy())
    assert torch.equal(buf.dones, column([0, 0, 1, 1, 0, 0, 1, 1, 0]))
    assert torch.equal(buf.valid, column([1, 1, 1, 0, 1, 1, 1, 0, 1]))
    assert torch.equal(buf.starts, column([1, 0, 0, 0, 1, 0, 0, 0, 1]))
    assert torch.equal(buf.rewards[~buf.valid], torch.zeros(4))
    assert not pending.any()  # step 8 truncated nothing: the next rollout's step 0 is valid


# ------------------------------------------------------------------------------ imitation
def _teacher_env(tiny_root: Path, num_envs: int = 4):
    from activerir.env.config import EnvConfig
    from activerir.env.environment import load_scenes
    from activerir.env.models import NearestEchoModel
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv

    cfg = EnvConfig(time_budget=12, sample_budget=3)
    scenes = load_scenes("train", "tiny", tiny_root, None)
    model = NearestEchoModel(spec_profile=scenes[0].spec_profile)
    return ActiveAcousticSamplingVectorEnv(num_envs, config=cfg, acoustic_model=model,
                                           tables=build_env_tables(scenes, cfg)), model


def test_imitation_lowers_the_students_loss_toward_the_teachers_actions(tiny_root) -> None:
    from activerir.training.distributed import DistInfo
    from activerir.training.imitation import (
        collect_teacher_rollout,
        imitation_loss,
        imitation_update,
        make_teacher,
    )
    from activerir.training.ppo import PPOConfig, RolloutBuffer

    torch.manual_seed(0)
    env, model = _teacher_env(tiny_root)
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny"))
    teacher = make_teacher("frontier", env, model, seed=0)
    cfg = PPOConfig(rollout_steps=13, epochs=8, minibatches=1)

    def rollout(seed: int) -> RolloutBuffer:
        buf = RolloutBuffer.for_policy(13, env.num_envs, policy, env.single_observation_space)
        obs, infos = env.reset(seed=seed)
        collect_teacher_rollout(env, policy, teacher, buf, obs, policy.initial_state(4),
                                np.zeros(4, bool), infos)
        return buf

    held_out = rollout(1000)
    with torch.no_grad():
        before, _ = imitation_loss(policy, held_out)
    opt = torch.optim.Adam(policy.trainable_parameters(), lr=3e-3)
    for i in range(6):
        imitation_update(policy, opt, rollout(i), cfg, DistInfo())
    with torch.no_grad():
        after, acc = imitation_loss(policy, held_out)
    assert float(before) > 1.6  # near uniform over 6 actions (log 6 = 1.79)
    print("imitation loss before / after, accuracy:", float(before), float(after), float(acc))
    assert float(after) < float(before) - 0.2, (float(before), float(after))
    assert float(acc) > 0.4


def test_oracle_teacher_samples_where_the_error_drops_and_needs_ground_truth(tiny_root
                                                                            ) -> None:
    from activerir.training.imitation import make_teacher

    env, model = _teacher_env(tiny_root, num_envs=2)
    teacher = make_teacher("oracle", env, model, seed=0)
    obs, infos = env.reset(seed=0)
    for _ in range(12):
        obs, _, _, trunc, infos = env.step(teacher.act(obs, infos))
    assert trunc.all() and (infos["context_count"] == 3).all()  # it spent its budget
    with pytest.raises(ValueError, match="unknown teacher 'genius'; known: frontier, oracle"):
        make_teacher("genius", env, model)
    st = env.tables.scenes[0]
    st.scene.meta["clean_renders"] = 0  # a dataset without the low-noise ground truth
    try:
        with pytest.raises(ValueError, match=f"teacher 'oracle' reads the low-noise ground "
                                             f"truth .* scene {st.scene.scene_id} lacks"):
            make_teacher("oracle", env, model)
    finally:
        st.scene.meta.pop("clean_renders")


def test_reach_teacher_walks_to_the_best_view_within_reach(tiny_root) -> None:
    """``reach`` spends its budget in time, never samples a view twice, and each target it
    walks to is the view within reach whose sample lowers the reward queries' error most."""
    from activerir.training.imitation import make_teacher

    env, model = _teacher_env(tiny_root, num_envs=2)
    teacher = make_teacher("reach", env, model, seed=0)
    assert teacher.gap == 12 // 3
    core = env.core
    obs, infos = env.reset(seed=0)
    chosen = []
    for _ in range(12):
        before = teacher.target.copy()
        obs, _, _, trunc, infos = env.step(teacher.act(obs, infos))
        for i in range(2):
            if teacher.target[i] >= 0 and teacher.target[i] != before[i]:
                chosen.append((i, int(teacher.target[i]), core.context[i, :core.taken[i]].copy(),
                               int(core.path[i, core.t[i] - 1])))
    assert trunc.all() and (infos["context_count"] == 3).all()  # it spent its budget
    for i in range(2):
        ctx = core.context[i, :3].tolist()
        assert len(set(ctx)) == 3  # no view twice
    assert chosen, "the teacher never walked anywhere"
    # replay one choice: from the view it chose at, the target beats every view in reach
    i, target, ctx, at = chosen[0]
    reach = teacher.paths(at, teacher.gap - 1)
    assert target in reach and target not in ctx.tolist()
    errs = {}
    for v in reach:
        if v in ctx.tolist():
            continue
        pred = model.predict(_context_with(core, i, ctx, v), _reward_queries(core, i))
        errs[v] = float(np.abs(np.asarray(pred) - _reward_targets(core, i)).mean())
    assert errs[target] == min(errs.values())
    with pytest.raises(ValueError, match="teacher 'reach' needs the reward renderer"):
        make_teacher("reach", env, None)


def _context_with(core, row, views, extra):
    scene_index = int(core.scene[row])
    return core._context_of_views(scene_index, np.append(views, extra))


def _reward_queries(core, row):
    from activerir.data.acoustic_model import Queries

    st = core.tables.scenes[core.scene[row]]
    return Queries(st.query_src, st.query_rcv)


def _reward_targets(core, row):
    return core.tables.scenes[core.scene[row]].query_mag


def test_imitate_then_init_from_then_ppo(tiny_root, tmp_path) -> None:
    bc = train_policy(_args(tiny_root, tmp_path / "bc", preset="tiny", imitate="frontier",
                            updates=3, rollout_steps=11))
    losses = [r["losses/imitation"] for r in bc["imitation"]]
    assert len(losses) == 3 and all(np.isfinite(losses))
    ppo = train_policy(_args(tiny_root, tmp_path / "ppo", preset="tiny", updates=1,
                             init_from=str(tmp_path / "bc" / "last.pt")))
    assert ppo["update"] == 1
    fresh = train_policy(_args(tiny_root, tmp_path / "fresh", preset="tiny", updates=1))
    assert fresh["update"] == 1
    a, b = _params(tmp_path / "ppo" / "last.pt"), _params(tmp_path / "fresh" / "last.pt")
    assert not all(torch.allclose(a[k], b[k]) for k in a)  # the warm start was used
    with pytest.raises(ValueError, match="--init-from .* policy config differs"):
        train_policy(_args(tiny_root, tmp_path / "x", preset="tiny-fast",
                           init_from=str(tmp_path / "bc" / "last.pt")))


# ------------------------------------------------------------------------------ Table II
@pytest.mark.parametrize("reward", sorted(REWARDS))
def test_every_ablation_reward_config_weights_its_terms(reward: str, tiny_root, tmp_path
                                                        ) -> None:
    from activerir.env.environment import load_scenes
    from activerir.env.models import NearestEchoModel
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv

    cfg = replace(TrainPolicyArgs(reward=reward, time_budget=8, sample_budget=4).env_config())
    r = cfg.reward
    on = {"acoustic": r.acoustic != 0, "coverage": r.coverage != 0, "novelty": r.novelty != 0}
    expected = {"activerir": (1, 1, 1), "coverage": (0, 1, 0), "novelty": (0, 0, 1),
                "exploration": (0, 1, 1), "coverage-acoustic": (1, 1, 0),
                "novelty-acoustic": (1, 0, 1), "local": (1, 1, 1),
                "uniform-sampling": (1, 1, 1), "activerir-uniform-prior": (1, 1, 1),
                "spread-sampling": (1, 1, 1), "activerir-spread-prior": (1, 1, 1)}[reward]
    assert tuple(int(v) for v in on.values()) == expected
    assert r.scope == ("local" if reward == "local" else "global")
    scenes = load_scenes("train", "tiny", tiny_root, None)
    env = ActiveAcousticSamplingVectorEnv(
        2, config=cfg, tables=build_env_tables(scenes, cfg),
        acoustic_model=NearestEchoModel(spec_profile=scenes[0].spec_profile))
    env.reset(seed=0)
    for action in (1, 1, 0, 1, 2, 1, 0, 1):  # forward, sampling, turns
        _, rew, _, _, info = env.step(np.full(2, action))
        comp = info["reward_components"]
        want = r.acoustic * comp["acoustic"] + r.coverage * comp["coverage"] + \
            r.novelty * comp["novelty"]
        assert np.allclose(rew, want)
    args = TrainPolicyArgs(reward=reward, preset="tiny", model="nearest", profile="tiny",
                           root=str(tiny_root), updates=1, num_envs=1, rollout_steps=3,
                           time_budget=5, sample_budget=2, val_episodes=0, progress=False,
                           threads=1, out=str(tmp_path / "run"))
    assert train_policy(args)["update"] == 1


def _sampling_after_init_from(tiny_root, tmp_path, reward: str, updates: int) -> str:
    """Trains a free-sampling policy in ``tmp_path/free``, then ``updates`` more with ``reward``
    from it (in ``tmp_path/<reward>``); the second run's ``PolicyConfig.sampling``."""
    train_policy(_args(tiny_root, tmp_path / "free", updates=1))
    res = train_policy(_args(tiny_root, tmp_path / reward, reward=reward,
                             init_from=str(tmp_path / "free" / "last.pt"), updates=updates))
    assert res["update"] == updates
    policy, _ = load_policy(tmp_path / reward / "last.pt")
    return policy.config.sampling


def test_uniform_sampling_policy_samples_on_the_schedule_and_learns_only_motions(
        tiny_root, tmp_path) -> None:
    """Table II's Uniform row: --reward uniform-sampling starts from any policy of the same
    network and samples every T / N steps whatever its weights, choosing only its motions."""
    from activerir.agents import make_agent
    from activerir.env.environment import ActiveAcousticSamplingEnv

    with pytest.raises(ValueError, match="fixes when the policy samples"):
        train_policy(_args(tiny_root, tmp_path / "x", reward="uniform-sampling",
                           imitate="frontier"))
    assert _sampling_after_init_from(tiny_root, tmp_path, "uniform-sampling", 2) == "uniform"
    # the same weights, freed to sample when they like, do not keep to the schedule
    for name in ("uniform-sampling", "free"):
        env = ActiveAcousticSamplingEnv("test", "tiny", data_root=tiny_root, time_budget=12,
                                        sample_budget=3)
        bits, motions = [], []
        for seed in range(4):
            obs, info = env.reset(seed=seed)
            agent = make_agent(str(tmp_path / name / "last.pt"), env.config, seed=seed)
            for _ in range(12):
                a = int(agent.act(obs, info))
                bits.append(a % 2)
                motions.append(a // 2)
                obs, _, _, _, info = env.step(a)
        schedule = [int(t % 4 == 0) for t in range(12)] * 4  # t = 0, 4, 8 of each episode
        if name == "uniform-sampling":
            assert bits == schedule
            assert len(set(motions)) > 1  # the motions are the policy's
        else:
            assert bits != schedule
    # the mask on the logits: one sample bit, the other three actions only
    logits = torch.zeros(2, 6)
    from activerir.models.policy import uniform_sampling_mask

    masked = uniform_sampling_mask(logits, torch.tensor([[1.0], [0.9]]),
                                   torch.tensor([[1.0], [2 / 3]]))
    probs = torch.softmax(masked, -1)
    assert torch.allclose(probs[0], torch.tensor([0, 1, 0, 1, 0, 1.0]) / 3)
    assert torch.allclose(probs[1], torch.tensor([1, 0, 1, 0, 1, 0.0]) / 3)


def test_uniform_prior_leans_the_sample_bit_toward_the_schedule(tiny_root, tmp_path) -> None:
    """--reward activerir-uniform-prior: the full reward, and a soft schedule on the sample bit
    (beyond the paper): due, sampling is e^prior times as likely as before; not due, that
    much less; the motions' odds are the network's, and the bit can still go either way."""
    from activerir.models.policy import UNIFORM_PRIOR_LOGIT, uniform_sampling_prior

    logits = torch.tensor([[0.0, 0.0, 1.0, 1.0, 2.0, 2.0], [0.0, 0.0, 1.0, 1.0, 2.0, 2.0]])
    lean = uniform_sampling_prior(logits, torch.tensor([[1.0], [0.9]]),
                                  torch.tensor([[1.0], [2 / 3]]))  # due, then not due
    odds = (lean[:, 1::2] - lean[:, 0::2])  # sample minus not, per motion
    assert torch.allclose(odds[0], torch.full((3,), UNIFORM_PRIOR_LOGIT))
    assert torch.allclose(odds[1], torch.full((3,), -UNIFORM_PRIOR_LOGIT))
    motions = torch.logsumexp(lean.view(2, 3, 2), -1)
    assert torch.allclose(motions[:, 1] - motions[:, 0], motions.new_full((2,), 1.0))
    assert _sampling_after_init_from(tiny_root, tmp_path, "activerir-uniform-prior",
                                     1) == "uniform-prior"


def test_spread_schedule_samples_new_places_on_pace(tiny_root, tmp_path) -> None:
    """The spread schedule (beyond the paper) reads the map observation: the first sample at
    once; later ones where no earlier sample lies within the radius, unless the agent is well
    ahead of the uniform schedule; near an earlier sample only once it falls behind; never
    with the budget spent. --reward activerir-spread-prior leans a policy toward it."""
    from activerir.models.policy import spread_sampling_due

    s = 64
    maps = torch.zeros(7, s, s, 4, dtype=torch.uint8)
    maps[1:, 32, 32 + 15, 3] = 255  # an earlier sample 1.5 m from the agent
    maps[6, 32, 32 + 15, 3] = 0
    maps[6, 32 - 25, 32, 3] = 255  # ... or one 2.5 m away
    # (time left, samples left) as fractions of T and N
    pace = torch.tensor([[1.0, 1.0],     # nothing sampled yet: due
                         [0.5, 0.5],     # on pace, an earlier sample near: not due
                         [0.5, 0.65],    # 3 of 20 behind, it within 2 m but not 1 m: due
                         [0.5, 0.75],    # 5 of 20 behind: due wherever the agent stands
                         [0.5, 0.0],     # budget spent: never
                         [0.5, 0.35],    # 3 ahead and near: not due
                         [0.5, 0.45],    # 1 ahead, the nearest sample 2.5 m away: due
                         [0.04, 0.1]])   # near the end, 2 left with 8 steps: due anywhere
    maps = torch.cat([maps, maps[1:2]])
    due = spread_sampling_due(maps, pace[:, :1], pace[:, 1:], radius_cells=20)
    assert due.tolist() == [True, False, True, True, False, False, True, True]
    maps[2, 32, 32 + 15, 3] = 0
    maps[2, 32, 32 + 9, 3] = 255  # behind, and the earlier sample under 1 m away: still not
    assert not bool(spread_sampling_due(maps[2:3], pace[2:3, :1], pace[2:3, 1:], 20)[0])
    maps[2, 32, 32 + 9, 3] = 0
    maps[2, 32, 32 + 11, 3] = 255  # behind, and 1.1 m away: due
    assert bool(spread_sampling_due(maps[2:3], pace[2:3, :1], pace[2:3, 1:], 20)[0])
    maps[1, 32, 32 + 15, 3] = 0
    maps[1, 32 + 20, 32, 3] = 255  # on pace, and the earlier sample two 1 m steps away: due
    assert bool(spread_sampling_due(maps[1:2], pace[1:2, :1], pace[1:2, 1:], 20)[0])
    assert _sampling_after_init_from(tiny_root, tmp_path, "activerir-spread-prior",
                                     1) == "spread-prior"
    with pytest.raises(ValueError, match="spread_cells"):
        PolicyConfig(spread_cells=1)


# ------------------------------------------------------------------------------ reward batching
def test_deferred_batched_rewards_equal_immediate_ones(tiny_root) -> None:
    """A rollout whose acoustic rewards are computed at its end, batched over contexts with
    the committed FS-RIR, gets the rewards of one renderer call per sample (autoresets and
    episodes that continue into the next rollout included)."""
    from activerir.env.config import EnvConfig, RewardConfig
    from activerir.env.environment import load_scenes
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.pretrained import default_weights
    from activerir.training.ppo import RolloutBuffer, collect_rollout

    scenes = load_scenes("train", "tiny", tiny_root, None)
    for scope in ("global", "local"):
        cfg = EnvConfig(time_budget=6, sample_budget=4, reward=RewardConfig(scope=scope))
        tables = build_env_tables(scenes, cfg)
        model = FSRIRModel.load(default_weights(), spec_profile=scenes[0].spec_profile)
        policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny"))
        rewards = []
        for defer in (False, True):
            env = ActiveAcousticSamplingVectorEnv(3, config=cfg, tables=tables,
                                                  acoustic_model=model)
            env.core.defer_acoustic = defer
            obs, _ = env.reset(seed=4)
            state, pending = policy.initial_state(3), np.zeros(3, bool)
            gen = torch.Generator().manual_seed(0)
            got = []
            for _ in range(3):  # 15 steps: two autoresets, an episode across rollouts
                buf = RolloutBuffer.for_policy(5, 3, policy, env.single_observation_space)
                obs, state, pending = collect_rollout(env, policy, buf, obs, state, pending,
                                                      gen)
                got.append(buf.rewards.clone())
            rewards.append(torch.cat(got))
        # Batched and one-at-a-time renderer calls sum float32 terms in another order; on some
        # CPUs their errors differ by ~1e-8 (1e-6 of an error near 1e-2), which lA = 2e5 turns
        # into ~2e-3 of reward. The tolerance is 1e-7 in error units; a reward computed on the
        # wrong context is off by the reward's own size (units to thousands). Measured here (2
        # cores, torch at 1 and 2 threads): at most 8.4e-9 in error units, 12x below the bound.
        atol = cfg.reward.acoustic * cfg.reward.error_gain * 1e-7
        assert torch.allclose(rewards[0], rewards[1], atol=atol, rtol=1e-4), \
            (rewards[0] - rewards[1]).abs().max()
        assert float(rewards[0].abs().sum()) > 0


def test_reward_by_view_id_equals_a_context_per_call(tiny_root) -> None:
    """The reward's per-view path (features and what each view saw kept per view id, the
    error computed in torch) gives the errors of a fresh Context and ``predict`` per call,
    for contexts that grow, repeat a view or start over, warmed or not."""
    from activerir.env.config import EnvConfig
    from activerir.env.core import EpisodeBatch
    from activerir.env.environment import load_scenes
    from activerir.env.rewards import query_errors
    from activerir.env.tables import build_env_tables
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.pretrained import default_weights

    scenes = load_scenes("train", "tiny", tiny_root, None)
    cfg = EnvConfig(time_budget=6, sample_budget=4)
    tables = build_env_tables(scenes, cfg)
    model = FSRIRModel.load(default_weights(), spec_profile=scenes[0].spec_profile)
    assert model.model.config.context_sight and model.model.config.query_locality
    lazy, warm = (EpisodeBatch(tables, cfg, 1, model) for _ in range(2))
    assert warm.warm_reward_views() == 4 * int(tables.node_offset[-1])
    rng = np.random.default_rng(3)
    for sc, st in enumerate(tables.scenes):
        first = 4 * int(tables.node_offset[sc])
        views = rng.choice(np.arange(first, 4 * int(tables.node_offset[sc + 1])), 6,
                           replace=False)
        queries = Queries(st.query_src, st.query_rcv)
        for ctx in (views[:1], views[:3], views[:6], views[[2, 2, 5]], views[[4, 0]]):
            want = query_errors(model.predict(lazy._context_of_global_views(ctx), queries),
                                st.query_mag)
            for core in (lazy, warm):
                got = core._view_errors.errors(ctx, sc, queries, st.query_mag)
                assert got.shape == want.shape and got.dtype == np.float64
                # float32 sums in two orders: at most 1.9e-6 relative measured (2 cores, torch
                # at 1 and 2 threads over these 30 contexts), 10x below the bound
                np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-9)
        assert not np.allclose(want, query_errors(model.predict(
            lazy._context_of_global_views(views[:1]), queries), st.query_mag), rtol=1e-3)
    mixed = np.array([0, 4 * int(tables.node_offset[1])])
    with pytest.raises(ValueError, match="more than one scene"):
        lazy._view_errors.errors(mixed, 0, queries, st.query_mag)
    with pytest.raises(ValueError, match="empty context"):
        lazy._view_errors.errors(np.array([], np.int64), 0, queries, st.query_mag)


def test_regression_negative_threads_is_a_message_not_a_traceback() -> None:
    """``train-policy --threads 0`` was fine but a negative count reached
    ``torch.set_num_threads`` (RuntimeError traceback; a fuzzer's known failure). Every
    command's numbers are now checked where the options are parsed: argparse's exit 2."""
    from activerir.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["train-policy", "--threads", "-1", "--profile", "tiny"])
    assert exc.value.code == 2


def test_first_n_scenes_of_a_partly_built_split(tiny_root, tmp_path) -> None:
    """``--num-train-scenes N`` trains on the split's first N scenes (a split whose later
    scenes are not built yet); N < 1 is refused by name."""
    run = train_policy(_args(tiny_root, tmp_path / "one", preset="tiny", updates=1,
                             num_train_scenes=1, num_val_scenes=1))
    assert run["update"] == 1
    with pytest.raises(ValueError, match="0 train scenes: expected at least 1"):
        train_policy(_args(tiny_root, tmp_path / "zero", preset="tiny", num_train_scenes=0))


def test_published_fast_policy_refers_to_the_committed_renderers_encoders(tmp_path) -> None:
    """A frozen-features policy's file was 2.8 MB, 2.4 of them a copy of the committed
    FS-RIR's encoders: published, it keeps a digest of them instead and takes them from the
    renderer on load; a policy whose encoders are another renderer's keeps its copy, and a
    digest that no longer matches the committed renderer is refused by name."""
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.policy import save_policy, slim_state
    from activerir.models.pretrained import CPU_WEIGHTS, DEFAULT_WEIGHTS

    # the committed lite renderer's encoders: named by its file
    lite = ActiveRIRPolicy(PolicyConfig.preset_config("fast", frozen_preset="cpu-lite"))
    lite.load_frozen_encoders(FSRIRModel.load(DEFAULT_WEIGHTS).model)
    _, lite_refs = slim_state(lite)
    assert lite_refs["frozen_from"] == DEFAULT_WEIGHTS.name
    # the cpu renderer's (every policy published before the lite one): "default", as then
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("fast"))
    policy.load_frozen_encoders(FSRIRModel.load(CPU_WEIGHTS).model)
    state, refs = slim_state(policy)
    assert refs["frozen_from"] == "default" and not any(k.startswith("frozen.") for k in state)
    save_policy(tmp_path / "slim.pt", policy, dict(refs), state_dict=state)
    save_policy(tmp_path / "full.pt", policy, {})
    assert (tmp_path / "slim.pt").stat().st_size < 0.3 * (tmp_path / "full.pt").stat().st_size
    back, _ = load_policy(tmp_path / "slim.pt")
    want = policy.state_dict()
    assert all(torch.equal(want[k], v) for k, v in back.state_dict().items())
    save_policy(tmp_path / "stale.pt", policy, {**refs, "frozen_digest": "0" * 16},
                state_dict=state)
    with pytest.raises(ValueError, match="digest 0000000000000000, the committed one"):
        load_policy(tmp_path / "stale.pt")
    with torch.no_grad():
        next(policy.frozen.parameters()).add_(1.0)  # encoders of some other renderer
    state, refs = slim_state(policy)
    assert refs == {} and any(k.startswith("frozen.") for k in state)


# ------------------------------------------------------------------------------ the guide
def test_guide_hints_frontiers_motion_from_observations_only(tiny_root) -> None:
    from activerir.agents.frontier import FrontierAgent
    from activerir.agents.guide import HINT_KEY, GuidedVectorEnv, hash_seed

    env, _ = _teacher_env(tiny_root, num_envs=3)
    guided = GuidedVectorEnv(env, seed=5)
    # the guide's seed after a reset with seed 0: the same random turns where it wanders
    frontier = FrontierAgent(12, 3, seed=hash_seed(5, 0), map_cell=env.config.map_cell,
                             map_size=env.config.map_size)
    obs, infos = guided.reset(seed=0)
    hinted, taken = [], []
    for _ in range(30):  # across two autoresets
        action = np.asarray(frontier.act({k: v for k, v in obs.items() if k != HINT_KEY},
                                         infos))
        hinted.append(obs[HINT_KEY].argmax(1))
        taken.append(action // 2)
        assert np.allclose(obs[HINT_KEY].sum(1), 1.0)  # one-hot
        obs, _, _, _, infos = guided.step(action)
    # following its hints is being the frontier agent: the same motions, step for step
    assert np.array_equal(np.array(hinted), np.array(taken))
    assert len(np.unique(np.array(taken))) == 3  # it turned both ways and went forward


def test_guided_policy_needs_its_hint_and_learns_to_follow_it(tiny_root, tmp_path) -> None:
    from activerir.agents.guide import GuidedVectorEnv
    from activerir.training.distributed import DistInfo
    from activerir.training.imitation import (
        collect_teacher_rollout,
        imitation_loss,
        imitation_update,
        make_teacher,
    )
    from activerir.training.ppo import PPOConfig, RolloutBuffer

    env, model = _teacher_env(tiny_root)
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny-guided"))
    with pytest.raises(ValueError, match="reads observation 'hint', which these observations "
                                         "lack"):
        policy.inputs(env.reset(seed=0)[0])

    def accuracy(guided: bool, updates: int) -> float:
        torch.manual_seed(0)
        pol = ActiveRIRPolicy(PolicyConfig.preset_config("tiny-guided" if guided else "tiny"))
        e = GuidedVectorEnv(env, seed=0) if guided else env
        teacher = make_teacher("frontier", e, model, seed=0)
        opt = torch.optim.Adam(pol.trainable_parameters(), lr=3e-3)
        bufs = []
        for i in range(updates + 1):
            buf = RolloutBuffer.for_policy(12, e.num_envs, pol, env.single_observation_space)
            obs, infos = e.reset(seed=100 * i)
            collect_teacher_rollout(e, pol, teacher, buf, obs, pol.initial_state(4),
                                    np.zeros(4, bool), infos)
            bufs.append(buf)
        for buf in bufs[1:]:
            imitation_update(pol, opt, buf, PPOConfig(rollout_steps=12, epochs=8,
                                                      minibatches=1), DistInfo())
        with torch.no_grad():
            _, acc = imitation_loss(pol, bufs[0])  # held out
        return float(acc)

    # untrained, it follows the hint with probability e^2 / (e^2 + 2) (the prior)
    obs, _ = GuidedVectorEnv(env, seed=0).reset(seed=0)
    o = policy.inputs(obs)
    logits, _, _ = policy({k: v[None] for k, v in o.items()}, policy.initial_state(4),
                          torch.ones(1, 4, dtype=torch.bool))
    p_motion = torch.softmax(logits[0], -1).view(4, 3, 2).sum(-1)  # (envs, motions)
    follow = p_motion[torch.arange(4), o["hint"].argmax(1)]
    assert torch.allclose(follow, torch.tensor(np.e ** 2 / (np.e ** 2 + 2)), atol=0.03)
    guided, plain = accuracy(True, 5), accuracy(False, 5)
    print("held-out imitation accuracy of frontier, guided / plain:", guided, plain)
    assert guided > 0.85 and guided > plain + 0.3
    # a guided checkpoint acts through make_agent in a single environment, its planner fed
    # from the observations and the collisions of info
    train_policy(_args(tiny_root, tmp_path / "run", preset="tiny-guided", imitate="frontier",
                       updates=2, rollout_steps=6))
    res = train_policy(_args(tiny_root, tmp_path / "run", preset="tiny-guided",
                             imitate="frontier", updates=3, rollout_steps=6,
                             resume=True))  # new episodes: the guide's maps are not saved
    assert res["update"] == 3
    _acts_a_whole_episode(tiny_root, tmp_path / "run" / "last.pt")


def test_critic_warmup_leaves_the_actor_as_it_was(tiny_root, tmp_path) -> None:
    imitated = tmp_path / "bc" / "last.pt"
    train_policy(_args(tiny_root, tmp_path / "bc", imitate="frontier", updates=2))
    train_policy(_args(tiny_root, tmp_path / "warm", init_from=str(imitated), updates=2,
                       critic_warmup=2))
    before, warm = _params(imitated), _params(tmp_path / "warm" / "last.pt")
    changed = {k for k in before if not torch.equal(before[k], warm[k])}
    assert changed == {"critic.weight", "critic.bias"}, changed
    train_policy(_args(tiny_root, tmp_path / "ppo", init_from=str(imitated), updates=3,
                       critic_warmup=2))  # the third update trains everything
    after = _params(tmp_path / "ppo" / "last.pt")
    assert not torch.equal(before["actor.weight"], after["actor.weight"])


def test_critic_lr_gives_the_critic_head_its_own_rate_and_resume_checks_it(tiny_root,
                                                                          tmp_path) -> None:
    from activerir.training.ppo import PPOConfig

    run = tmp_path / "run"
    train_policy(_args(tiny_root, run, updates=1, lr=1e-4, critic_lr=1e-2))
    raw = torch.load(run / "last.pt", map_location="cpu", weights_only=False)
    groups = raw["optimizer"]["param_groups"]
    assert [g["lr"] for g in groups] == [1e-4, 1e-2]
    assert len(groups[1]["params"]) == 2  # the critic head's weight and bias
    assert train_policy(_args(tiny_root, run, updates=2, lr=1e-4, critic_lr=1e-2,
                              resume=True))["update"] == 2
    with pytest.raises(ValueError, match="2 parameter group.*this run 1 .*--critic-lr"):
        train_policy(_args(tiny_root, run, updates=3, lr=1e-4, resume=True))
    with pytest.raises(ValueError, match="critic_lr"):
        PPOConfig(critic_lr=-1.0)


def test_explained_variance_of_a_critic() -> None:
    from activerir.training.ppo import explained_variance

    g = torch.tensor([[1.0, 2.0], [3.0, 6.0]])
    valid = torch.tensor([[True, True], [True, False]])  # the 6 is left out
    assert explained_variance(g, g, valid) == 1.0  # a perfect critic
    assert abs(explained_variance(torch.full_like(g, 2.0), g, valid)) < 1e-6  # the mean
    assert explained_variance(-g, g, valid) < 0  # worse than the mean
    assert math.isnan(explained_variance(g, torch.ones_like(g), valid))  # nothing to explain


def test_regression_guided_validation_repeats_exactly(tiny_root) -> None:
    """A seeded reset reseeds the guide's planner too: two validations of one policy give the
    same episodes (the planner's random turns once made them differ)."""
    from activerir.agents.guide import GuidedVectorEnv
    from activerir.training.policy import run_policy_episodes

    env, model = _teacher_env(tiny_root, num_envs=3)
    guided = GuidedVectorEnv(env, seed=10_000)
    torch.manual_seed(0)
    policy = ActiveRIRPolicy(PolicyConfig.preset_config("tiny-guided")).eval()
    runs = [run_policy_episodes(policy, guided, model, seed=7) for _ in range(3)]
    assert runs[0] == runs[1] == runs[2]


def test_regression_teachers_in_a_guided_env_teach_the_hinted_motion(tiny_root) -> None:
    """Where the planner has no frontier left it turns at random; a teacher with a generator
    of its own then disagreed with the hint (imitation accuracy fell from 0.89 to 0.68 on the
    cpu data). In a guided env the teachers' motion is the hint."""
    from activerir.agents.guide import HINT_KEY, GuidedVectorEnv
    from activerir.env.config import EnvConfig
    from activerir.env.environment import load_scenes
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.training.imitation import make_teacher

    cfg = EnvConfig(time_budget=80, sample_budget=4)  # long enough to run out of frontiers
    scenes = load_scenes("train", "tiny", tiny_root, None)
    env = GuidedVectorEnv(ActiveAcousticSamplingVectorEnv(
        2, config=cfg, tables=build_env_tables(scenes, cfg)), seed=1)
    teacher = make_teacher("frontier", env, None, seed=2)  # another seed than the guide's
    obs, infos = env.reset(seed=0)
    for _ in range(80):
        action = np.asarray(teacher.act(obs, infos))
        assert np.array_equal(action // 2, obs[HINT_KEY].argmax(1))
        obs, _, _, _, infos = env.step(action)
