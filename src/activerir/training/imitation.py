"""Warm start by imitation (beyond the paper): behaviour cloning of a teacher, for
``activerir train-policy --imitate TEACHER``; PPO then starts from it with ``--init-from``.

The teacher acts in the training environments and the student (the policy, which sees only
its observations) learns to give the teacher's actions the highest probability along the
teacher's trajectories: the loss is the cross-entropy of the student's logits against the
teacher's actions over the valid steps of a rollout (the autoreset step is left out, as in
PPO). Teachers:

- ``frontier``: :class:`~activerir.agents.frontier.FrontierAgent` (moves to the nearest
  frontier of its own map, samples every T / N steps); observations only.
- ``oracle``: frontier's motions, and samples where the reward renderer's error on the scene's
  reward queries drops most (privileged: it reads the queries' low-noise ground truth and the
  true poses). At a step with samples left it computes the gain of sampling here,
  L(context) - L(context + this view); it samples when the gain is at least the mean gain it
  has seen this episode (at least ``T / 2N`` steps after its last sample), or when it must to
  spend its budget. One renderer call per episode and step: slower than PPO's rollouts.
- ``reach``: chooses *where* to sample as well (privileged, as ``oracle``): after each sample
  it scores every view it can walk to before its next sample is due by the same gain, walks
  to the best by a shortest motion sequence and samples there (:class:`ReachTeacher`). One
  renderer call per view within reach per sample.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from activerir.env.core import EpisodeBatch, episode_starts
from activerir.env.rewards import query_errors
from activerir.models.policy import ActiveRIRPolicy
from activerir.training.distributed import DistInfo, average_gradients
from activerir.training.ppo import OnStep, PPOConfig, RolloutBuffer, record_step

TEACHERS = ("frontier", "oracle", "reach")


def _frontier(cfg: Any, seed: int | None) -> Any:
    """The teachers' frontier explorer; in a guided env (observations with a ``hint``) its
    motion *is* the hint, so the student is taught the motion it is hinted, even where the
    planner has no frontier left and turns at random (two generators would disagree there)."""
    from activerir.agents.frontier import FrontierAgent
    from activerir.models.policy import HINT_KEY

    class HintedFrontier(FrontierAgent):
        def motions(self, obs: dict[str, np.ndarray], collided: np.ndarray) -> np.ndarray:
            if HINT_KEY in obs:
                return np.asarray(obs[HINT_KEY]).argmax(-1)
            return super().motions(obs, collided)

    return HintedFrontier(cfg.time_budget, cfg.sample_budget, seed, map_cell=cfg.map_cell,
                          map_size=cfg.map_size)


def _check_privileged(core: EpisodeBatch, model: Any, name: str) -> None:
    """ValueError unless every scene has the reward queries' low-noise ground truth and a
    reward renderer is given: what a privileged teacher measures its gains with."""
    for st in core.tables.scenes:
        renders = int(st.scene.meta.get("clean_renders", 0))
        if renders < 1 or not np.isfinite(st.query_mag).all():
            raise ValueError(
                f"teacher {name!r} reads the low-noise ground truth of the reward queries "
                f"(eval_mag_a / eval_mag_b, clean_renders >= 1), which scene "
                f"{st.scene.scene_id} lacks (clean_renders = {renders}): rebuild the "
                "dataset with activerir build-data, or imitate 'frontier'")
    if model is None:
        raise ValueError(f"teacher {name!r} needs the reward renderer (--model) to measure "
                         "where the error drops")


def _context_errors(core: EpisodeBatch, model: Any, row: int,
                    extra_view: int | None = None) -> np.ndarray:
    """(K,) errors on episode ``row``'s reward queries given its context (plus
    ``extra_view``), by ``model``: through the reward's per-view path when it is the reward's
    renderer."""
    from activerir.data.acoustic_model import Queries

    if model is core.model:
        return core.context_errors(row, extra_view)
    st = core.tables.scenes[core.scene[row]]
    pred = model.predict(core.context_of(row, extra_view), Queries(st.query_src, st.query_rcv))
    return query_errors(np.asarray(pred, np.float32), st.query_mag)


class OracleTeacher:
    """Frontier motions; samples where the error on the reward queries drops most (privileged:
    reads the vector env's episode state and the queries' ground truth)."""

    def __init__(self, core: EpisodeBatch, model: Any, seed: int | None = None) -> None:
        cfg = core.cfg
        _check_privileged(core, model, "oracle")
        self.core, self.model = core, model
        self.frontier = _frontier(cfg, seed)
        b = core.num_envs
        self.gain_sum, self.gain_n = np.zeros(b), np.zeros(b)
        self.last_sample = np.full(b, -10**6)
        self.min_gap = max(1, cfg.time_budget // (2 * cfg.sample_budget))

    def _errors(self, row: int, extra_view: int) -> np.ndarray:
        return _context_errors(self.core, self.model, row, extra_view)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        motion = np.asarray(self.frontier.act(obs, info)) // 2
        core, cfg = self.core, self.core.cfg
        rows = np.arange(core.num_envs)
        sample = np.zeros(core.num_envs, bool)
        new = core.t == 0
        self.gain_sum[new], self.gain_n[new], self.last_sample[new] = 0.0, 0.0, -10**6
        for i in rows:
            left = cfg.sample_budget - int(core.taken[i])
            if left <= 0:
                continue
            t = int(core.t[i])
            if core.taken[i] == 0:  # nothing to improve on yet: the first sample at once
                sample[i] = True
            elif t - self.last_sample[i] >= self.min_gap:
                prev = core.errors[i]
                gain = float(prev.mean() - self._errors(int(i), int(core.view[i])).mean()) \
                    if prev is not None else 0.0
                mean = self.gain_sum[i] / max(self.gain_n[i], 1.0)
                self.gain_sum[i] += gain
                self.gain_n[i] += 1
                must = cfg.time_budget - t <= left * self.min_gap
                sample[i] = must or (gain > 0 and gain >= mean)
            if sample[i]:
                self.last_sample[i] = t
        return 2 * motion + sample


class ReachTeacher:
    """Walks to the view within reach whose sample lowers the error on the reward queries most,
    and samples there (privileged: reads the vector env's episode state, its motion table and
    the queries' ground truth).

    The first sample is taken at the start. A sample's step turns left (it cannot collide);
    from the view it reaches, every view at most ``gap - 1`` motions away (``gap = T // N``:
    the cadence that spends the budget; breadth first over the motion table, blocked moves
    left out) that is not in the context yet is scored by L(context) - L(context + view), and
    the best is walked to along a shortest motion sequence (a deviation, under actuation
    noise, is re-planned from the view reached). With no sample left it turns in place.
    """

    def __init__(self, core: EpisodeBatch, model: Any, seed: int | None = None) -> None:
        _check_privileged(core, model, "reach")
        self.core, self.model = core, model
        cfg = core.cfg
        self.gap = max(1, cfg.time_budget // cfg.sample_budget)
        self.target = np.full(core.num_envs, -1, np.int64)
        self.scored = 0  # renderer calls made (what the teacher costs)

    def paths(self, view: int, depth: int) -> dict[int, list[int]]:
        """Every view at most ``depth`` motions from ``view``, with a shortest motion sequence
        to it (no blocked MoveForward)."""
        tab = self.core.tables
        out: dict[int, list[int]] = {view: []}
        ring = [view]
        for _ in range(depth):
            nxt = []
            for v in ring:
                for m in range(3):
                    w = int(tab.view_next[v, m])
                    if not tab.view_collide[v, m] and w not in out:
                        out[w] = out[v] + [m]
                        nxt.append(w)
            ring = nxt
        return out

    def choose(self, row: int, view: int) -> int:
        """The best view within ``gap - 1`` motions of ``view`` by the gain (the nearest of
        equals; ``view`` itself if nothing in reach is new)."""
        core = self.core
        taken = set(core.context[row, : core.taken[row]].tolist())
        reach = [v for v in self.paths(view, self.gap - 1) if v not in taken]
        if not reach:
            return view
        now = float(_context_errors(core, self.model, row).mean())
        gains = [now - float(_context_errors(core, self.model, row, v).mean()) for v in reach]
        self.scored += len(reach) + 1
        return reach[int(np.argmax(gains))]  # reach is in breadth-first order: nearest first

    def _next_motion(self, row: int, view: int) -> int | None:
        """The next motion toward episode ``row``'s target (chosen now if it has none, again
        if a deviation left it out of reach), or None where the target is reached."""
        from activerir.env.config import MOVE_FORWARD

        if self.target[row] < 0:
            self.target[row] = self.choose(row, view)
        path = self.paths(view, 4 * self.gap).get(int(self.target[row]))
        if path is None:
            self.target[row] = self.choose(row, view)
            path = self.paths(view, self.gap).get(int(self.target[row]), [MOVE_FORWARD])
        return path[0] if path else None

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        from activerir.env.config import TURN_LEFT

        core, cfg = self.core, self.core.cfg
        out = np.zeros(core.num_envs, np.int64)
        for i in range(core.num_envs):
            view, t = int(core.view[i]), int(core.t[i])
            if t == 0:
                self.target[i] = -1
            left = cfg.sample_budget - int(core.taken[i])
            if left <= 0:
                out[i] = 2 * TURN_LEFT
                continue
            must = core.taken[i] == 0 or cfg.time_budget - t <= left  # at once, or must
            motion = None if must else self._next_motion(i, view)
            if motion is None:  # sample here, turning (a turn cannot collide)
                out[i] = 2 * TURN_LEFT + 1
                self.target[i] = -1
            else:
                out[i] = 2 * motion
        return out


def make_teacher(name: str, env: Any, model: Any, seed: int | None = None) -> Any:
    """Teacher ``name`` (:data:`TEACHERS`) for vector env ``env``; ValueError naming the
    known ones, or the ground truth a teacher needs and the dataset lacks."""
    cfg = env.config
    if name == "frontier":
        return _frontier(cfg, seed)
    if name == "oracle":
        return OracleTeacher(env.core, model, seed)
    if name == "reach":
        return ReachTeacher(env.core, model, seed)
    raise ValueError(f"unknown teacher {name!r}; known: {', '.join(TEACHERS)}")


def collect_teacher_rollout(env: Any, policy: ActiveRIRPolicy, teacher: Any, buf: RolloutBuffer,
                            obs: dict[str, np.ndarray], state: torch.Tensor,
                            pending: np.ndarray, infos: dict[str, Any] | None,
                            on_step: OnStep | None = None,
                            ) -> tuple[dict[str, np.ndarray], torch.Tensor, np.ndarray,
                                       dict[str, Any] | None]:
    """Fill ``buf`` with ``buf.steps`` steps of ``env`` with the teacher acting; the student's
    inputs and GRU state follow the teacher's trajectory. Returns obs, state, pending, infos
    to continue from (as :func:`~activerir.training.ppo.collect_rollout`)."""
    buf.state0 = state.clone()
    for t in range(buf.steps):
        o = policy.inputs(obs)
        starts = episode_starts(o)
        buf.put_obs(t, o)
        buf.starts[t] = starts
        with torch.no_grad():
            _, _, state = policy({k: v[None] for k, v in o.items()}, state, starts[None])
        action = np.asarray(teacher.act(obs, infos), np.int64)
        obs, rew, _, trunc, infos = env.step(action)
        buf.actions[t] = torch.as_tensor(action)
        pending = record_step(buf, t, rew, trunc, pending, infos, on_step)
    return obs, state, pending, infos


def imitation_loss(policy: ActiveRIRPolicy, buf: RolloutBuffer, cols: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(cross-entropy of the student's logits against the buffer's actions, accuracy of its
    most likely action) over the valid steps of environments ``cols`` (default all)."""
    cols = torch.arange(buf.num_envs) if cols is None else cols
    obs = {k: v[:, cols] for k, v in buf.obs.items()}
    logits, _, _ = policy(obs, buf.state0[cols], buf.starts[:, cols])  # (L, b, A)
    m = buf.valid[:, cols].to(torch.float32)
    n = m.sum().clamp(min=1)
    ce = torch.nn.functional.cross_entropy(logits.flatten(0, 1), buf.actions[:, cols].flatten(),
                                           reduction="none").view_as(m)
    acc = ((logits.argmax(-1) == buf.actions[:, cols]).float() * m).sum() / n
    return (ce * m).sum() / n, acc


def imitation_update(policy: ActiveRIRPolicy, opt: torch.optim.Optimizer, buf: RolloutBuffer,
                     cfg: PPOConfig, info: DistInfo, generator: torch.Generator | None = None
                     ) -> dict[str, float]:
    """Behaviour-cloning epochs over one teacher rollout (minibatches by environment, as
    PPO's); gradients averaged over DD-PPO ranks. Returns ``losses/imitation`` (mean
    cross-entropy) and ``losses/imitation_accuracy``."""
    b = buf.num_envs
    per = max(1, b // cfg.minibatches)
    log: dict[str, list[float]] = {}
    for _ in range(cfg.epochs):
        order = torch.randperm(b, generator=generator)
        for start in range(0, b, per):
            loss, acc = imitation_loss(policy, buf, order[start: start + per])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            average_gradients(policy.trainable_parameters(), info)
            torch.nn.utils.clip_grad_norm_(policy.trainable_parameters(), cfg.max_grad_norm)
            opt.step()
            log.setdefault("losses/imitation", []).append(float(loss.detach()))
            log.setdefault("losses/imitation_accuracy", []).append(float(acc))
    return {k: float(np.mean(v)) for k, v in log.items()}


__all__ = ["TEACHERS", "OracleTeacher", "collect_teacher_rollout", "imitation_loss",
           "imitation_update", "make_teacher"]
