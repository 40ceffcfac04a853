"""``activerir train-policy``: train the ActiveRIR sampling policy with (DD-)PPO (Sec. IV-A).

The reward is the environment's audio-visual reward with the renderer frozen (``--model``:
the committed renderer by default, level-cpu, the paper's FS-RIR with a level corrector;
``fsrir`` for the committed FS-RIR alone, as in the paper; ``nearest`` for the nearest-echo
model).
The paper's reward ablations (Table II) are named reward configs (``--reward``):

- ``activerir``: lA rA + lV rV + lN rN (the paper's);
- ``coverage`` (V), ``novelty`` (N), ``exploration`` (V + N): no acoustic term;
- ``coverage-acoustic`` (V + A), ``novelty-acoustic`` (N + A);
- ``local``: the acoustic term on the query nearest to the agent (with V + N);
- ``uniform-sampling``: the full reward, but the policy samples on the uniform baseline's
  schedule (every T / N steps) and learns only where to go (``PolicyConfig.sampling``);
- ``activerir-uniform-prior`` (beyond the paper): the full reward, and that schedule as a soft
  prior on the sample bit (``PolicyConfig.sampling = "uniform-prior"``);
- ``spread-sampling`` and ``activerir-spread-prior`` (beyond the paper): the same with the
  spread schedule (a sample on reaching a place 2 m from every earlier one, paced against the
  uniform schedule; read from the map observation) fixed, or as a soft prior
  (``PolicyConfig.sampling`` ``spread`` and ``spread-prior``).

Every ``--val-every`` updates the policy runs ``--val-episodes`` seeded episodes on the
validation split and the mean final STFT L1 (the renderer on the scene's evaluation queries
given the episode's samples, the paper's metric) is logged; ``best.pt`` keeps the best.
``last.pt`` is written every few minutes and on interrupt; ``--resume`` continues from it
(``--resume-from``: from a given checkpoint): weights, optimizer, update count and, for every
process, its RNG states and its environments' episodes, which continue where they stopped, so
a resumed run reaches the parameters of an uninterrupted one (:mod:`activerir.training.
resume`). A checkpoint of another policy preset, reward, teacher or observation space is
refused, naming both. ``totals`` in the checkpoint and in ``train_result.json`` add up the
steps, wall time and runs of every run that continued it. The learning curves (validation
final STFT L1 and return, training return, against those steps) are written as
``learning_curve.json`` and ``.png`` at every validation and at the end
(:mod:`activerir.training.curves`).

Beyond the paper: ``--imitate TEACHER`` trains the policy by behaviour cloning of a teacher
instead of PPO (:mod:`activerir.training.imitation`), and ``--init-from CKPT`` starts PPO from
such a checkpoint's weights (a frozen-features policy keeps the encoders it was trained on).
``--preset fast`` reads frozen FS-RIR features of its views and
echoes (:mod:`activerir.models.policy`), for throughput. With ``--defer-rewards`` the
acoustic rewards of a rollout are computed at its end in batched renderer calls (the same
rewards; TensorBoard's ``episode/return`` then leaves the acoustic term out).

Several processes: ``torchrun --nproc-per-node P -m activerir train-policy ...`` (DD-PPO:
each process steps its own environments, gradients are averaged).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from activerir.data.acoustic_model import AcousticModel
from activerir.env.config import EnvConfig, RewardConfig
from activerir.env.core import episode_starts
from activerir.models.acoustic import acoustic_model_from_spec
from activerir.models.checkpoint import rng_state, set_rng_state
from activerir.models.policy import ActiveRIRPolicy, PolicyConfig, load_policy, save_policy
from activerir.training.curves import write_curves
from activerir.training.distributed import DistInfo, all_gather, cleanup, init_distributed
from activerir.training.ppo import (
    PPOConfig,
    RolloutBuffer,
    bootstrap_value,
    collect_rollout,
    make_optimizer,
    ppo_update,
)
from activerir.training.runloop import RunLoop, print_result

#: the paper's reward variants (Table II) as RewardConfig overrides
REWARDS: dict[str, dict[str, Any]] = {
    "activerir": {},
    "coverage": {"acoustic": 0.0, "novelty": 0.0},
    "novelty": {"acoustic": 0.0, "coverage": 0.0},
    "exploration": {"acoustic": 0.0},
    "coverage-acoustic": {"novelty": 0.0},
    "novelty-acoustic": {"coverage": 0.0},
    "local": {"scope": "local"},
    "uniform-sampling": {},
    "activerir-uniform-prior": {},
    "spread-sampling": {},
    "activerir-spread-prior": {},
}
#: rewards (the full one) whose policy's sample bit follows a schedule
#: (``PolicyConfig.sampling``): "uniform", Table II's passive "Uniform" row, chooses only its
#: motions; "uniform-prior" (beyond the paper) has the schedule as a soft prior; "spread" and
#: "spread-prior" (beyond the paper) the same with the spread schedule
REWARD_SAMPLING = {"uniform-sampling": "uniform", "activerir-uniform-prior": "uniform-prior",
                   "spread-sampling": "spread", "activerir-spread-prior": "spread-prior"}


@dataclass(frozen=True)
class TrainPolicyArgs:
    """activerir train-policy"""

    preset: str = "cpu"  # cpu, paper, fast, fast-guided (beyond the paper), tiny(-fast, -guided)
    reward: str = "activerir"  # reward (Table II names: see the module docstring)
    model: str = "default"  # reward renderer: default (committed level-cpu), nearest, or a .pt
    reference_error: float | None = None  # rescale rA by 8e-3 / this (see RewardConfig)
    profile: str = "cpu"  # dataset profile: tiny, cpu or paper
    root: str = "data"  # dataset root
    out: str = "runs/policy-cpu"  # run folder: checkpoints, logs, config
    updates: int = 500  # PPO updates (each: num_envs x rollout_steps steps per process)
    num_envs: int = 8  # environments per process
    rollout_steps: int = PPOConfig.rollout_steps  # steps per environment per update
    epochs: int = PPOConfig.epochs  # PPO epochs per update
    minibatches: int = PPOConfig.minibatches  # minibatches per epoch
    lr: float = PPOConfig.lr  # Adam learning rate
    clip: float = PPOConfig.clip  # PPO clip
    entropy_coef: float = PPOConfig.entropy_coef  # entropy bonus
    reward_scale: float = PPOConfig.reward_scale  # rewards are multiplied by this for learning
    gamma: float = PPOConfig.gamma  # discount (1: the return is the episode's whole error drop)
    gae_lambda: float = PPOConfig.gae_lambda  # GAE lambda
    critic_warmup: int = 0  # first updates train only the critic's head (after --init-from)
    critic_lr: float = 0.0  # the critic head's own learning rate (0: --lr)
    time_budget: int = EnvConfig.time_budget  # T
    sample_budget: int = EnvConfig.sample_budget  # N
    seed: int = 0  # run seed
    val_every: int = 25  # updates between validations (0: only at the end)
    val_episodes: int = 8  # validation episodes, seeded, the same every time (0: no validation)
    val_split: str = "val"  # split validated on
    num_train_scenes: int | None = None  # use only the first N training scenes (all: None)
    num_val_scenes: int | None = None  # validate on only the first N scenes of val_split
    checkpoint_minutes: float = 5.0  # minutes between last.pt checkpoints
    max_minutes: float = 0.0  # stop (with a checkpoint) after this many minutes (0: no limit)
    resume: bool = False  # continue from out/last.pt (its run settings must be this run's)
    resume_from: str = ""  # continue from this checkpoint instead (implies --resume)
    init_from: str = ""  # start from this policy checkpoint's weights (e.g. an --imitate run)
    imitate: str = ""  # behaviour cloning of a teacher (frontier, oracle, reach) instead of PPO
    reward_queries: int = 60  # K, fixed queries per scene of the acoustic reward (paper: 60)
    defer_rewards: bool = False  # compute a rollout's acoustic rewards at its end, batched
    pose_noise: bool = False  # train under the report's pose and actuation noise
    pose_estimate: str = "lattice"  # the agent's pose under noise: lattice (corrected) or reading
    threads: int = 0  # torch threads (0: torch's default)
    progress: bool = True  # show a progress bar

    def ppo(self) -> PPOConfig:
        return PPOConfig(rollout_steps=self.rollout_steps, epochs=self.epochs,
                         minibatches=self.minibatches, lr=self.lr, clip=self.clip,
                         entropy_coef=self.entropy_coef, reward_scale=self.reward_scale,
                         gamma=self.gamma, gae_lambda=self.gae_lambda,
                         critic_warmup=self.critic_warmup, critic_lr=self.critic_lr)

    def policy_config(self) -> PolicyConfig:
        """The preset's policy config (sampling on the uniform schedule for such a reward)."""
        sampling = REWARD_SAMPLING.get(self.reward, "policy")
        if sampling in ("uniform", "spread") and self.imitate:
            raise ValueError(f"--reward {self.reward} fixes when the policy samples; a "
                             f"teacher's samples (--imitate {self.imitate}) cannot be "
                             "imitated by it: train the imitation with another reward and "
                             "start from it with --init-from")
        return replace(PolicyConfig.preset_config(self.preset), sampling=sampling)

    def env_config(self) -> EnvConfig:
        if self.reward not in REWARDS:
            raise ValueError(f"unknown reward {self.reward!r}; known: {', '.join(REWARDS)}")
        over = dict(REWARDS[self.reward])
        over["num_queries"] = self.reward_queries
        if self.reference_error is not None:
            over["reference_error"] = self.reference_error
        from activerir.env.config import PoseNoise

        return EnvConfig(time_budget=self.time_budget, sample_budget=self.sample_budget,
                         reward=replace(RewardConfig(), **over),
                         pose_noise=PoseNoise.default_noisy() if self.pose_noise else PoseNoise(),
                         pose_estimate=self.pose_estimate)


class EpisodeStats:
    """Per-environment running returns; finished episodes' returns and final errors."""

    def __init__(self, num_envs: int) -> None:
        self.ret = np.zeros(num_envs)
        self.done: list[dict[str, float]] = []

    def add(self, rewards: np.ndarray, valid: np.ndarray) -> None:
        self.ret += np.where(valid, rewards, 0.0)

    def finish(self, i: int, **values: float) -> None:
        self.done.append({"return": float(self.ret[i]), **values})
        self.ret[i] = 0.0

    def pop(self) -> dict[str, float]:
        if not self.done:
            return {}
        keys = self.done[0].keys()
        out = {f"episode/{k}": float(np.mean([d[k] for d in self.done])) for k in keys}
        out["episode/count"] = float(len(self.done))
        self.done = []
        return out


def run_policy_episodes(policy: ActiveRIRPolicy, env: Any, model: AcousticModel, seed: int,
                        deterministic: bool = False) -> list[dict[str, float]]:
    """One episode in each of a vector env's environments, seeded ``seed + i``; per episode
    the return, final STFT L1 on the evaluation queries, samples taken and explored area."""
    b = env.num_envs
    obs, _ = env.reset(seed=seed)
    state = policy.initial_state(b)
    gen = torch.Generator().manual_seed(seed)
    ret = np.zeros(b)
    out: list[dict[str, float] | None] = [None] * b
    for _ in range(env.config.time_budget):
        o = policy.inputs(obs)
        starts = episode_starts(o)
        action, _, _, state = policy.act(o, state, starts, deterministic, gen)
        obs, rew, _, trunc, info = env.step(action.numpy())
        ret += rew
        for i in np.flatnonzero(trunc):
            out[i] = {"return": float(ret[i]), "final_error": env.core.eval_error(i, model),
                      "samples": float(info["context_count"][i]),
                      "explored_area": float(info["explored_area"][i])}
    assert all(o is not None for o in out), "every episode ends after T steps"
    return out  # type: ignore[return-value]


def _load_weights(policy: ActiveRIRPolicy, path: str,
                  loaded: tuple[ActiveRIRPolicy, dict[str, Any]]) -> dict[str, Any]:
    """``--init-from``: the weights of policy checkpoint ``path`` (``loaded``: what
    :func:`load_policy` read from it) into ``policy`` (same architecture); returns the
    checkpoint's compute totals (empty if it has none)."""
    other, raw = loaded
    # the same network: only when it may sample (PolicyConfig.sampling) can differ
    mine, theirs = asdict(replace(policy.config, sampling="policy")), asdict(
        replace(other.config, sampling="policy"))
    if theirs != mine:
        diff = {k: (v, mine[k]) for k, v in theirs.items() if mine[k] != v}
        raise ValueError(f"--init-from {path}: its policy config differs from this run's "
                         f"(field: (checkpoint, this run)) {diff}; train with its preset "
                         f"({other.config.preset}) and reward, or start from scratch")
    policy.load_state_dict(other.state_dict())
    return dict(raw["extra"].get("totals", {}))


def _scenes(split: str, a: TrainPolicyArgs, n: int | None) -> list[Any]:
    """The built scenes of ``split`` (the first ``n`` if given); never built on first use
    here: a training run names its data."""
    from activerir.env.environment import load_scenes

    if n is None:
        return load_scenes(split, a.profile, a.root, None, build_missing=False)
    from activerir.data.build import load_split

    if n < 1:
        raise ValueError(f"{n} {split} scenes: expected at least 1 (or leave it out: all)")
    return load_split(split, a.profile, a.root, n)


def train_policy(a: TrainPolicyArgs) -> dict[str, Any]:
    from activerir.env.tables import build_env_tables
    from activerir.env.vector import ActiveAcousticSamplingVectorEnv
    from activerir.training.imitation import (
        collect_teacher_rollout,
        imitation_update,
        make_teacher,
    )
    from activerir.training.resume import check_resume, observation_signature, pack, unpack

    info: DistInfo = init_distributed()
    if a.threads:
        torch.set_num_threads(a.threads)
    out = Path(a.out)
    last, best = out / "last.pt", out / "best.pt"
    cfg_env, ppo = a.env_config(), a.ppo()
    torch.manual_seed(a.seed * 1000 + info.rank)

    train_scenes = _scenes("train", a, a.num_train_scenes)
    model = acoustic_model_from_spec(a.model, train_scenes[0].spec_profile)
    env = ActiveAcousticSamplingVectorEnv(
        a.num_envs, config=cfg_env, acoustic_model=model,
        tables=build_env_tables(train_scenes, cfg_env))
    warm_s = time.perf_counter()
    if env.core.warm_reward_views() and info.is_main and a.progress:  # per-view work, once
        print(f"reward renderer: every view of {len(train_scenes)} scenes encoded in "
              f"{time.perf_counter() - warm_s:.1f} s", file=sys.stderr)
    val_env = None
    if info.is_main and a.val_episodes > 0:
        val_scenes = _scenes(a.val_split, a, a.num_val_scenes)
        val_env = ActiveAcousticSamplingVectorEnv(
            a.val_episodes, config=cfg_env, acoustic_model=model,
            tables=build_env_tables(val_scenes, cfg_env))
    policy_cfg = a.policy_config()
    if policy_cfg.guided:  # the guide's hint is an observation of the policy's (see guide.py)
        from activerir.agents.guide import GuidedVectorEnv

        env = GuidedVectorEnv(env, seed=a.seed * 1000 + info.rank)
        if val_env is not None:
            val_env = GuidedVectorEnv(val_env, seed=10_000)
    teacher = make_teacher(a.imitate, env, model, seed=a.seed * 1000 + info.rank) \
        if a.imitate else None
    # the same rewards, computed in batches at the end of each rollout (EpisodeBatch.
    # flush_acoustic); the final-error term needs them at once
    env.core.defer_acoustic = a.defer_rewards and teacher is None and cfg_env.reward.final == 0

    source = None
    init = load_policy(a.init_from) if a.init_from else None
    if policy_cfg.features == "frozen" and init is not None:  # a warm start keeps the
        # encoders it was trained on (loaded with its weights below)
        policy_cfg = replace(policy_cfg, frozen_preset=init[0].config.frozen_preset)
    elif policy_cfg.features == "frozen":
        source = _frozen_source(model, a.model)
        # the frozen encoders read their inputs as the renderer's preset
        policy_cfg = replace(policy_cfg, frozen_preset=source.config.preset)
    policy = ActiveRIRPolicy(policy_cfg)
    if source is not None:
        policy.load_frozen_encoders(source)
    warm_totals = _load_weights(policy, a.init_from, init) if init is not None else {}
    policy.train()
    opt = make_optimizer(policy, ppo)
    from activerir.models.acoustic import renderer_digest

    renderer = renderer_digest(a.model) or a.model  # the weights "default" resolves to now
    run_sig = {"preset": a.preset, "reward": a.reward, "imitate": a.imitate,
               "num_envs": a.num_envs, "renderer": renderer, "reward_config": json.loads(json.dumps(
                   asdict(cfg_env.reward))),
               "observation": observation_signature(
                   asdict(cfg_env), policy.input_space(env.single_observation_space))}

    update, best_val = 0, math.inf
    history: list[dict[str, float]] = []
    train_curve: list[dict[str, float]] = []  # per update with finished training episodes
    imitation_log: list[dict[str, float]] = []
    totals: dict[str, Any] = {"steps": 0, "wall_s": 0.0, "runs": 0}
    rank_state: dict[str, Any] | None = None
    resume_path = a.resume_from or (str(last) if a.resume and last.exists() else "")
    if resume_path:
        saved, raw = load_policy(resume_path)
        extra = raw["extra"]
        if "run" not in extra:
            raise ValueError(f"{resume_path}: holds no training state to resume from (a "
                             "published policy?); use --init-from for its weights")
        check_resume(resume_path, extra["run"], run_sig)
        if raw["optimizer"] is None:
            raise ValueError(f"{resume_path}: has no optimizer state to resume from; use "
                             "--init-from for its weights")
        policy.load_state_dict(saved.state_dict())
        groups = len(raw["optimizer"].get("param_groups", []))
        if groups != len(opt.param_groups):
            raise ValueError(f"{resume_path}: its optimizer has {groups} parameter group(s), "
                             f"this run {len(opt.param_groups)} (--critic-lr gives the critic "
                             "its own): resume with the checkpoint's --critic-lr, or start a "
                             "new run with --init-from")
        opt.load_state_dict(raw["optimizer"])
        update, best_val = int(extra["update"]), float(extra["best_val"])
        history = list(extra.get("history", []))
        train_curve = list(extra.get("train_curve", []))
        totals = dict(extra.get("totals", totals))
        ranks = extra.get("ranks", [])
        if len(ranks) != info.world_size:
            raise ValueError(f"{resume_path}: saved by {len(ranks)} processes, this run has "
                             f"{info.world_size}; resume with the same number of processes")
        rank_state = unpack(ranks[info.rank])
    totals["runs"] = int(totals["runs"]) + 1
    earlier_commands = list(totals.get("commands", []))
    totals["commands"] = [*earlier_commands, train_command(asdict(a))]
    if warm_totals:  # the compute of the run this one started from (e.g. the imitation)
        totals["init_from"] = {"checkpoint": a.init_from, **warm_totals}
    if info.distributed:  # every process starts from rank 0's weights
        import torch.distributed as dist

        for p in policy.state_dict().values():
            dist.broadcast(p, 0)
    warm_frozen_features(policy, env.tables)

    buf = RolloutBuffer.for_policy(ppo.rollout_steps, a.num_envs, policy,
                                   env.single_observation_space)
    gen = torch.Generator().manual_seed(a.seed * 1000 + info.rank)
    infos: dict[str, Any] | None = None
    if rank_state is None:
        obs, infos = env.reset(seed=(a.seed * 1000 + info.rank) * a.num_envs)
        state = policy.initial_state(a.num_envs)
        pending = np.zeros(a.num_envs, bool)  # awaiting the autoreset step
    else:  # continue every episode where it stopped, with this rank's generators
        set_rng_state(rank_state["rng"])
        gen.set_state(torch.as_tensor(rank_state["gen"]))
        obs = env.set_state(rank_state["env"])
        state = torch.as_tensor(rank_state["gru"]).clone()
        pending = np.asarray(rank_state["pending"], bool).copy()
        if teacher is not None:  # a teacher's maps are not saved: new episodes
            obs, infos = env.reset(seed=(a.seed * 1000 + info.rank) * a.num_envs + update)
            state = policy.initial_state(a.num_envs)
            pending = np.zeros(a.num_envs, bool)
    stats = EpisodeStats(a.num_envs)
    run = RunLoop(info, out, {
        "args": asdict(a), "policy": asdict(policy.config), "ppo": asdict(ppo),
        "env": asdict(cfg_env), "world_size": info.world_size,
        "reward_model": type(model).__name__, "reward_renderer": renderer,
        "train_scenes": env.tables.scene_ids},
        desc="train-policy", unit="update", total=a.updates, initial=update,
        progress=a.progress, max_minutes=a.max_minutes, checkpoint_minutes=a.checkpoint_minutes)
    steps_done = 0

    def run_totals() -> dict[str, Any]:
        """Steps, wall time and runs of every run that continued this one, up to now."""
        return {**totals, "steps": int(totals["steps"]) + steps_done,
                "wall_s": float(totals["wall_s"]) + run.elapsed()}

    def extra_state() -> dict[str, Any]:
        """Run state for a checkpoint; collective (every rank calls it, rank 0 keeps it)."""
        env.core.flush_acoustic()  # pending only after an error inside a rollout
        mine = pack({"rng": rng_state(), "gen": gen.get_state().numpy(),
                     "env": env.get_state(), "gru": state.numpy(), "pending": pending})
        ranks = all_gather(mine, info)
        return {"update": update, "best_val": best_val, "history": history,
                "train_curve": train_curve, "args": asdict(a), "env": asdict(cfg_env),
                "run": run_sig, "ranks": ranks, "totals": run_totals()}

    curve_meta = {"label": f"{a.preset} {a.reward}", "preset": a.preset, "reward": a.reward,
                  "val_split": a.val_split, "val_episodes": a.val_episodes}

    def save_curves() -> None:
        if info.is_main:
            write_curves(out, history, train_curve, curve_meta)

    def validate() -> float:
        assert val_env is not None
        eps = run_policy_episodes(policy.eval(), val_env, model, seed=10_000)
        policy.train()
        v = float(np.mean([e["final_error"] for e in eps]))
        row = {"update": update, "steps": run_totals()["steps"], "val_final_error": v,
               "val_return": float(np.mean([e["return"] for e in eps])),
               "val_samples": float(np.mean([e["samples"] for e in eps])),
               "val_explored_area": float(np.mean([e["explored_area"] for e in eps]))}
        history.append(row)
        run.log({f"eval/{k[4:]}": val for k, val in row.items()
                 if k not in ("update", "steps")}, update)
        save_curves()
        return v

    def on_step(rew: np.ndarray, valid: np.ndarray, trunc: np.ndarray,
                step_infos: dict[str, Any]) -> None:
        stats.add(rew, valid)
        if info.is_main:
            for i in np.flatnonzero(trunc):
                stats.finish(i, samples=float(step_infos["context_count"][i]),
                             explored_area=float(step_infos["explored_area"][i]))

    try:
        if info.is_main and val_env is not None and update == 0 and a.updates > 0:
            # where the curve starts: the initial (or warm-started) policy on validation
            best_val = validate()
            save_slim(best, policy, {"update": 0, "best_val": best_val, "history": history,
                                     "args": asdict(a), "env": asdict(cfg_env), "run": run_sig,
                                     "totals": run_totals()})
        while update < a.updates and not run.stop:
            policy.train()
            t_roll = time.monotonic()
            if teacher is not None:
                obs, state, pending, infos = collect_teacher_rollout(
                    env, policy, teacher, buf, obs, state, pending, infos, on_step)
            else:
                obs, state, pending = collect_rollout(env, policy, buf, obs, state, pending,
                                                      gen, on_step)
            steps_done += ppo.rollout_steps * a.num_envs * info.world_size
            rollout_s = time.monotonic() - t_roll
            if teacher is not None:
                losses = imitation_update(policy, opt, buf, ppo, info, generator=gen)
            else:
                last_value = bootstrap_value(policy, obs, state)
                losses = ppo_update(policy, opt, buf, last_value, ppo, info, generator=gen,
                                    critic_only=update < ppo.critic_warmup)
            update += 1
            run.bar.update()
            if info.is_main:
                ep = stats.pop()
                run.log({**losses, **ep, "perf/steps_per_s": steps_done / run.elapsed(),
                         "perf/rollout_s": rollout_s}, update)
                if "episode/return" in ep:
                    run.bar.set_postfix_str(f"return {ep['episode/return']:.1f}")
                    train_curve.append({"update": update, "steps": run_totals()["steps"],
                                        "return": ep["episode/return"],
                                        "samples": ep["episode/samples"]})
            if teacher is not None:
                imitation_log.append({"update": update, **losses})
            if info.is_main and val_env is not None and (
                    (a.val_every and update % a.val_every == 0) or update == a.updates):
                v = validate()
                if v < best_val:
                    best_val = v
                    save_slim(best, policy, {"update": update, "best_val": best_val,
                                               "history": history, "args": asdict(a),
                                               "env": asdict(cfg_env), "run": run_sig,
                                               "totals": run_totals()})
                run.bar.write(f"update {update}: val final STFT L1 {v * 1e3:.3f}e-3 "
                              f"(best {best_val * 1e3:.3f}e-3)")
            # every rank takes part in a checkpoint (its state is gathered): rank 0 decides
            if run.checkpoint_due() and update < a.updates:
                ex = extra_state()
                if info.is_main:
                    save_slim(last, policy, ex, opt)
                run.checkpointed()
    finally:
        run.bar.close()
        ex = extra_state()
        if info.is_main:
            save_slim(last, policy, ex, opt)
            save_curves()
        run.close()
        cleanup(info)
    result = {"update": update, "best_val_final_error": best_val, "history": history,
              "stopped_early": update < a.updates,
              "steps_per_s": steps_done / max(run.elapsed(), 1e-9),
              "this_run": {"steps": steps_done, "wall_s": run.elapsed()},
              "totals": ex["totals"], "imitation": imitation_log}
    run.write_result(result)
    if info.is_main:
        _write_run_card(out, result, asdict(a), earlier_commands, info.world_size,
                        f"`{a.model}` ({type(model).__name__}, digest {renderer})")
    return result


def _write_run_card(out: Path, result: dict[str, Any], args: dict[str, Any],
                    earlier: list[str], world_size: int = 1, renderer: str = "") -> None:
    from activerir.io import write_text_atomic
    from activerir.training.curves import RUN_CARD, run_card

    write_text_atomic(out / RUN_CARD, run_card(result, args, [*earlier, train_command(args)],
                                               world_size, renderer))


def save_slim(path: Path, policy: ActiveRIRPolicy, extra: dict[str, Any],
              optimizer: torch.optim.Optimizer | None = None) -> Path:
    """A training checkpoint without a frozen-features policy's encoders where they are a
    committed renderer's (:func:`~activerir.models.policy.slim_state`: most of its bytes; a
    run's state is small enough to commit); :func:`load_policy` restores them."""
    from activerir.models.policy import slim_state

    state, tag = slim_state(policy)
    return save_policy(path, policy, {**extra, **tag}, optimizer, state_dict=state)


def train_command(args: dict[str, Any]) -> str:
    """The train-policy command line of a run's saved args: the flags that differ from the
    defaults (args this version does not know are left out)."""
    from dataclasses import fields

    from activerir.io import changed_flags

    known = {f.name for f in fields(TrainPolicyArgs)}
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in args.items() if k in known}
    return "activerir train-policy" + changed_flags(TrainPolicyArgs(**kw))


def _frozen_source(model: AcousticModel, spec: str) -> torch.nn.Module:
    """The FS-RIR whose encoders a frozen-features policy copies: the reward renderer if it
    is one (the base of a level corrector over one), else the committed FS-RIR."""
    from activerir.models.acoustic import FSRIRModel
    from activerir.models.level import LevelCorrectedModel

    if isinstance(model, LevelCorrectedModel):
        model = model.base
    if isinstance(model, FSRIRModel):
        return model.model
    from activerir.models.pretrained import default_weights

    weights = default_weights()
    if weights is None:
        raise ValueError(f"a frozen-features policy copies an FS-RIR's encoders; --model "
                         f"{spec!r} is not an FS-RIR and this checkout has no committed one")
    return FSRIRModel.load(weights).model


def warm_frozen_features(policy: ActiveRIRPolicy, tables: Any) -> float:
    """Encode every view and echo of ``tables`` into a frozen-features policy's cache (what
    train-policy does at its start); seconds taken (0 for a policy with learned encoders)."""
    if policy.frozen is None:
        return 0.0
    t0 = time.perf_counter()
    for s in range(0, len(tables.rgb), 256):
        sl = slice(s, s + 256)
        policy.frozen.views(tables.rgb[sl], tables.depth[sl])
        policy.frozen.echoes(tables.echo_logmag[sl])
    return time.perf_counter() - t0


def cmd_train_policy(a: TrainPolicyArgs) -> int:
    print_result(train_policy(a))
    return 0


__all__ = ["REWARDS", "TrainPolicyArgs", "cmd_train_policy", "run_policy_episodes",
           "train_command", "train_policy"]
