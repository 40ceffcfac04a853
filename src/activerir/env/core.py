"""The task's state machine over a batch of B episodes, as array operations.

:class:`EpisodeBatch` holds every episode's state in arrays with a leading episode axis and
advances any subset of them with one :meth:`EpisodeBatch.step`: no Python loop over episodes,
except the acoustic model's calls on sampling steps (a model predicts for one context at a
time). Both the single environment (B = 1) and the batched one run on it, so they agree by
construction; what differs is only who draws the episode starts.

Memory per episode is bounded: one uint32 map grid, a visit-count grid, the T + 1 poses of its
trajectory, its N context entries and K query errors.

Step t, action (motion, sample), at pose P_t where view V_t was observed:
1. Sample (if samples remain) appends (A_t, V_t, P_t) to the context, before the move;
2. the motion is applied: MoveForward follows the graph edge at the heading, or stays and
   records a collision when there is none; turns change the heading by 90 degrees;
3. the new view's cells are ORed into the map, the new 1 m cell's visit count grows by one;
4. rewards: coverage and novelty from 3; acoustic from the context grown in 1;
5. the observation carries the echo A_t sampled in 1 (pre-emptive sampling), else zeros.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.env.config import EnvConfig
from activerir.env.mapping import SAMPLED, VISITED, egocentric_crop, mark_views
from activerir.env.pose import (
    draw_noise,
    from_relative,
    heading_theta,
    pose_observation,
    snap_increment,
    step_noise,
    wrap_angle,
)
from activerir.env.rewards import (
    acoustic_reward,
    coverage_reward,
    empty_context_errors,
    nearest_query,
    novelty_reward,
    query_errors,
)
from activerir.env.tables import EnvTables, echo_magnitude

OPTION_KEYS = ("scene_id", "node", "heading")
COMPONENTS = ("acoustic", "coverage", "novelty", "final")


def episode_starts(obs: dict[str, Any]) -> Any:
    """(B,) True where a batch of observations (numpy or torch) is its episode's first:
    ``time_left`` (steps left / T) is 1 only before the first step. Agents and the policy
    start their per-episode state there (a vector env autoresets without telling them)."""
    return obs["time_left"][:, 0] >= 1.0


@dataclass(frozen=True)
class EpisodeStart:
    """Where an episode begins: scene index, scene-local node, heading, and its pose-noise
    increments (T, 2, 3) (zeros when noise is off)."""

    scene: int
    node: int
    heading: int
    noise: np.ndarray


def draw_start(rng: np.random.Generator, tables: EnvTables, cfg: EnvConfig,
               options: dict[str, Any] | None) -> EpisodeStart:
    """An episode start from ``rng``: scene uniform over the split, node uniform over its
    graph, heading uniform over 4 (each pinned instead by ``options`` if given there)."""
    options = dict(options or {})
    unknown = set(options) - set(OPTION_KEYS)
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; expected any of "
                         f"{list(OPTION_KEYS)}")
    if options.get("scene_id") is not None:
        scene = tables.scene_index(str(options["scene_id"]))
    else:
        scene = int(rng.integers(len(tables.scenes)))
    nn = tables.scenes[scene].scene.num_nodes
    if options.get("node") is not None:
        node = int(options["node"])
        if not 0 <= node < nn:
            raise ValueError(f"reset option node={node} is outside scene "
                             f"{tables.scene_ids[scene]}'s nodes 0..{nn - 1}")
    else:
        node = int(rng.integers(nn))
    if options.get("heading") is not None:
        heading = int(options["heading"])
        if heading not in (0, 1, 2, 3):
            raise ValueError(f"reset option heading={heading}: expected 0..3 (k * 90 degrees)")
    else:
        heading = int(rng.integers(4))
    return EpisodeStart(scene, node, heading, draw_noise(rng, cfg.time_budget, cfg.pose_noise))


class EpisodeBatch:
    """B episodes' state and their dynamics.

    The pose of an episode is a global view id ``4 * g + k`` (node g, heading k); transitions,
    positions and map cells are table lookups on it.

    Args:
        tables: the scenes' precomputed tables.
        cfg: budgets, map and reward settings.
        num_envs: B.
        model: the acoustic model of the reward (required when the acoustic or the final-error
            weight is non-zero; unused otherwise).
    """

    def __init__(self, tables: EnvTables, cfg: EnvConfig, num_envs: int,
                 model: AcousticModel | None) -> None:
        if cfg.reward.needs_model and model is None:
            raise ValueError("the acoustic reward (or the final-error term) is on but no "
                             "acoustic model was given; pass one (e.g. NearestEchoModel) or "
                             "set RewardConfig(acoustic=0, final=0)")
        self.tables, self.cfg = tables, cfg
        self.model = model if cfg.reward.needs_model else None
        b, t, n = num_envs, cfg.time_budget, cfg.sample_budget
        self.num_envs = b
        self.cell_area = cfg.map_cell**2
        self.noisy = cfg.pose_noise.enabled
        self.grid = np.zeros((b, tables.grid_size), np.uint32)
        self.visits = np.zeros((b, tables.coarse_size), np.int32)
        self.view = np.zeros(b, np.int64)  # global view ids 4 * node + heading
        self.start_view = np.zeros(b, np.int64)
        self.start_rot = np.zeros((b, 2, 2))  # scene -> start-frame rotation
        self.scene = np.zeros(b, np.int64)
        self.t = np.zeros(b, np.int64)
        self.taken = np.zeros(b, np.int64)
        self.context = np.full((b, n), -1, np.int64)  # global view ids of the samples
        self.context_step = np.full((b, n), -1, np.int64)
        self.context_reading = np.zeros((b, n, 3))  # pose readings at the samples
        self.last_echo = np.full(b, -1, np.int64)  # view sampled on the previous step
        self.explored = np.zeros(b, np.int64)  # explored cells
        self.pose_err = np.zeros((b, 3))
        # pose_estimate "lattice": the estimate, updated by each step's change of raw reading
        # (without noise the reading is the pose: nothing to correct)
        self.lattice = cfg.pose_estimate == "lattice" and cfg.pose_noise.enabled
        self.pose_est = np.zeros((b, 3))
        self.noise = np.zeros((b, t, 2, 3))
        self.path = np.full((b, t + 1), -1, np.int64)  # views visited, step by step
        self.collided = np.zeros(b, bool)
        self.ignored = np.zeros(b, bool)
        self.components = np.zeros((len(COMPONENTS), b))
        self.errors: list[np.ndarray | None] = [None] * b  # per-query errors of the context
        self.error_mean = np.full(b, np.nan)  # their mean L_t (NaN: no sample yet)
        self.started = np.zeros(b, bool)
        self.serial = np.zeros(b, np.int64)  # episodes started in each row so far
        self.calls = 0  # step() calls so far (deferred rewards name the call they belong to)
        self.defer_acoustic = False
        self._pending: list[tuple[int, int, int, np.ndarray, int | None]] = []
        self._chain: dict[tuple[int, int], np.ndarray] = {}
        self._eval_targets: dict[int, np.ndarray] = {}  # per scene index, for eval_error
        # a renderer that keeps per-view work across calls (FSRIRModel.view_errors) serves the
        # per-step reward from view ids; any other model gets a Context per call
        self._view_errors = (self.model.view_errors(self._context_of_global_views)
                             if hasattr(self.model, "view_errors") else None)

    @property
    def node(self) -> np.ndarray:
        """(B,) global node ids."""
        return self.view // 4

    @property
    def heading(self) -> np.ndarray:
        return self.view % 4

    # ------------------------------------------------------------------ reset
    def reset(self, rows: np.ndarray, starts: list[EpisodeStart]) -> None:
        """Start episodes ``rows`` (R,) at ``starts``."""
        rows = np.asarray(rows, np.int64)
        tab = self.tables
        view = np.array([4 * (tab.node_offset[s.scene] + s.node) + s.heading for s in starts],
                        np.int64)
        theta0 = heading_theta(view % 4)
        c, s_ = np.cos(theta0), np.sin(theta0)
        self.start_rot[rows] = np.stack([np.stack([c, s_], -1), np.stack([-s_, c], -1)], 1)
        self.scene[rows] = [s.scene for s in starts]
        self.view[rows] = view
        self.start_view[rows] = view
        self.t[rows] = 0
        self.taken[rows] = 0
        self.context[rows] = -1
        self.context_step[rows] = -1
        self.context_reading[rows] = 0.0
        self.last_echo[rows] = -1
        self.pose_err[rows] = 0.0
        self.pose_est[rows] = 0.0
        self.noise[rows] = np.stack([s.noise for s in starts])
        self.path[rows] = -1
        self.path[rows, 0] = view
        self.collided[rows] = False
        self.ignored[rows] = False
        self.components[:, rows] = 0.0
        self.grid[rows] = 0
        self.visits[rows] = 0
        self.explored[rows] = mark_views(self.grid, tab.explored, tab.occupied, view, rows)
        self.grid[rows, tab.view_cell[view]] |= VISITED
        self.visits[rows, tab.view_coarse[view]] = 1
        for r in rows:
            self.errors[r] = None  # an empty context has no prediction yet
        self.error_mean[rows] = np.nan
        self.started[rows] = True
        self.serial[rows] += 1

    # ------------------------------------------------------------------ step
    def step(self, rows: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Advance episodes ``rows`` (R,) by ``actions`` (R,) in 0..5; returns rewards (R,).

        The caller checks that the rows are running and the actions valid.
        """
        cfg, tab, rcfg = self.cfg, self.tables, self.cfg.reward
        motion, want = np.divmod(actions, 2)
        here = self.view[rows]

        # 1. sample at the current pose, before moving
        can = (want == 1) & (self.taken[rows] < cfg.sample_budget)
        self.ignored[rows] = (want == 1) & ~can
        self.last_echo[rows] = np.where(can, here, -1)
        sampled = rows[can]
        if len(sampled):
            slot = self.taken[sampled]
            self.context[sampled, slot] = here[can]
            self.context_step[sampled, slot] = self.t[sampled]
            self.context_reading[sampled, slot] = self.pose_reading(sampled)
            self.taken[sampled] += 1
            self.grid[sampled, tab.view_cell[here[can]]] |= SAMPLED

        # 2. move
        raw_before = self.raw_reading(rows) if self.lattice else None
        view = tab.view_next[here, motion]
        collide = tab.view_collide[here, motion]
        self.view[rows] = view
        self.collided[rows] = collide
        t = self.t[rows] + 1
        self.t[rows] = t
        self.path[rows, t] = view
        if self.noisy:
            self.pose_err[rows] = step_noise(self.pose_err[rows], self.noise[rows, t - 1],
                                             ~collide, motion == 0)
        if raw_before is not None:
            est = self.pose_est[rows] + snap_increment(self.raw_reading(rows) - raw_before)
            est[:, 2] = wrap_angle(est[:, 2])
            self.pose_est[rows] = est

        # 3. map and visits
        explored_prev = self.explored[rows]
        explored = explored_prev + mark_views(self.grid, tab.explored, tab.occupied, view, rows)
        self.explored[rows] = explored
        self.grid[rows, tab.view_cell[view]] |= VISITED
        coarse = tab.view_coarse[view]
        visits = self.visits[rows, coarse] + 1
        self.visits[rows, coarse] = visits

        # 4. rewards, in COMPONENTS order
        comp = np.zeros((len(COMPONENTS), len(rows)))
        comp[1] = coverage_reward(explored_prev * self.cell_area, explored * self.cell_area,
                                  self.cell_area)
        comp[2] = novelty_reward(visits)
        if self.model is not None and self.defer_acoustic:
            if rcfg.final != 0.0:
                raise ValueError("deferred acoustic rewards do not support the final-error "
                                 "term (RewardConfig.final != 0); do not defer them")
            for i in np.flatnonzero(can):
                self._defer(int(rows[i]))
        elif self.model is not None:
            for i in np.flatnonzero(can):
                comp[0, i] = self._acoustic_gain(int(rows[i])) * rcfg.error_gain
            if rcfg.final != 0.0:
                for i in np.flatnonzero(t >= cfg.time_budget):
                    r = int(rows[i])
                    err = self.errors[r]
                    if err is None:  # nothing sampled: the error of predicting silence
                        err = tab.scenes[self.scene[r]].query_err0
                    comp[3, i] = -float(err.mean()) * rcfg.error_gain
        self.components[:, rows] = comp
        self.calls += 1
        weights = np.array([rcfg.acoustic, rcfg.coverage, rcfg.novelty, rcfg.final])
        return weights @ comp

    # ------------------------------------------------------------------ deferred rewards
    def _defer(self, row: int) -> None:
        """Record the sample just added to episode ``row`` for :meth:`flush_acoustic`."""
        views = self.context[row, : self.taken[row]].copy()
        local = None
        if self.cfg.reward.scope == "local":
            st = self.tables.scenes[self.scene[row]]
            local = nearest_query(self.tables.view_xy[views[-1]], views[-1] % 4 * np.pi / 2,
                                  st.query_rcv)
        self._pending.append((self.calls, row, int(self.serial[row]), views, local))

    def flush_acoustic(self) -> list[tuple[int, int, float]]:
        """With ``defer_acoustic`` set, :meth:`step` leaves the acoustic reward out (0 in its
        return and in ``components``) and records each sample; this computes them all at once
        (in batches, with the model's ``errors_many`` when it has one) and returns
        ``(call, row, weighted acoustic reward)`` per sample: the reward :meth:`step` call
        number ``call`` (:attr:`calls` before it) would have added for episode row ``row``.

        The rewards are those of immediate computation: each episode's samples are scored
        in order, L_{t-1} being the error of its previous sample's context (none for its
        first). The observations never depend on them, so a PPO rollout may defer its
        rewards to its end. ``info["acoustic_error"]`` lags until the flush.
        """
        if not self._pending:
            return []
        assert self.model is not None, "deferred rewards come from the reward's model"
        from activerir.data.acoustic_model import Queries

        pending, self._pending = self._pending, []
        contexts, queries, targets = [], [], []
        for _, _, _, views, _ in pending:
            sc = int(self.tables.node_scene[views[0] // 4])
            st = self.tables.scenes[sc]
            contexts.append(self._context_of_views(sc, views))
            queries.append(Queries(st.query_src, st.query_rcv))
            targets.append(st.query_mag)
        if hasattr(self.model, "errors_many"):
            errors = self.model.errors_many(contexts, queries, targets)
        else:
            errors = [query_errors(np.asarray(self.model.predict(c, q), np.float32), g)
                      for c, q, g in zip(contexts, queries, targets, strict=True)]
        rcfg = self.cfg.reward
        out = []
        for (call, row, serial, _, local), new in zip(pending, errors, strict=True):
            prev = self._chain.get((row, serial))
            self._chain[(row, serial)] = new
            gain = 0.0 if prev is None else acoustic_reward(prev, new, rcfg.scope, local)
            out.append((call, row, rcfg.acoustic * gain * rcfg.error_gain))
        self._chain = {k: v for k, v in self._chain.items() if k[1] == self.serial[k[0]]}
        for (row, _), err in self._chain.items():  # the running episodes' latest errors
            self.errors[row] = err
            self.error_mean[row] = err.mean()
        return out

    def _acoustic_gain(self, row: int) -> float:
        """L_{t-1} - L_t for the sample just added to episode ``row`` (updates its errors)."""
        prev = self.errors[row]
        new = self.context_errors(row)
        self.errors[row] = new
        self.error_mean[row] = new.mean()
        if prev is None:
            # The first sample: a renderer predicts nothing from an empty context, so there is
            # no L_{t-1} to improve on. Scoring it against predicting silence instead would
            # make the first sample's reward a large constant of the model's bias (negative
            # for NearestEchoModel, whose echoes are louder than distant RIRs), teaching
            # the policy not to sample at all.
            return 0.0
        scope = self.cfg.reward.scope
        local = None
        if scope == "local":
            view = int(self.context[row, self.taken[row] - 1])
            st = self.tables.scenes[self.scene[row]]
            local = nearest_query(self.tables.view_xy[view], view % 4 * np.pi / 2, st.query_rcv)
        return acoustic_reward(prev, new, scope, local)

    def context_errors(self, row: int, extra_view: int | None = None) -> np.ndarray:
        """(K,) errors of the model on the fixed queries given episode ``row``'s context
        (``extra_view``: as it would be after sampling that global view id too)."""
        sc = int(self.scene[row])
        st = self.tables.scenes[sc]
        assert self.model is not None, "context_errors needs the reward's acoustic model"
        queries = Queries(st.query_src, st.query_rcv)
        views = self._views_of(row, extra_view)
        if self._view_errors is not None:
            return self._view_errors.errors(views, sc, queries, st.query_mag)
        pred = self.model.predict(self._context_of_views(sc, views), queries)
        return query_errors(np.asarray(pred, np.float32), st.query_mag)

    def eval_error(self, row: int, model: AcousticModel, samples: int | None = None,
                   poses: str = "true") -> float:
        """Mean STFT L1 of ``model`` on episode ``row``'s scene's evaluation queries against
        their low-noise ground truth, given the first ``samples`` of its context (default all):
        the paper's metric, an episode's final error. With no sample, the error of predicting
        silence (the reward's L_0). The ground truth is computed once per scene."""
        taken = int(self.taken[row])
        n = taken if samples is None else samples
        if not 0 <= n <= taken:
            raise ValueError(f"samples={n}: episode {row} has {taken} samples")
        # here, not at the top: data.contexts imports the model interface from env
        from activerir.data.contexts import eval_targets

        sc = int(self.scene[row])
        scene = self.tables.scenes[sc].scene
        gt = self._eval_targets.get(sc)
        if gt is None:
            gt = self._eval_targets[sc] = eval_targets(scene)
        if n == 0:
            return float(empty_context_errors(gt).mean())
        context = self._context_of_views(sc, self.context[row, :n])
        if poses == "reading":  # the poses the agent believes it sampled at
            context = replace(context, poses=self.believed_poses(row)[:n])
        elif poses != "true":
            raise ValueError(f"poses={poses!r}: expected 'true' or 'reading'")
        pred = model.predict(context, Queries(scene.eval_src, scene.eval_rcv))
        return float(query_errors(np.asarray(pred, np.float32), gt).mean())

    def believed_poses(self, row: int) -> np.ndarray:
        """(C, 3) scene-frame poses of episode ``row``'s samples as the agent believes them:
        its pose estimates at the samples, placed from the start pose (which it knows)."""
        c, start = int(self.taken[row]), int(self.start_view[row])
        return from_relative(self.context_reading[row, :c], self.tables.view_xy[start][None]
                             .repeat(c, 0), np.full(c, float(heading_theta(start % 4))))

    def _context_of_views(self, scene_index: int, views: np.ndarray) -> Context:
        """The context of global view ids ``views`` of scene ``scene_index`` (true poses)."""
        scene = self.tables.scenes[scene_index].scene
        local = views - 4 * self.tables.node_offset[scene_index]
        n, k = local // 4, local % 4
        poses = np.column_stack([scene.nodes[n], heading_theta(k)])
        return Context(poses=poses, echo_mag=echo_magnitude(self.tables.echo_logmag[views]),
                       rgb=scene.rgb[n, k], depth=scene.depth[n, k].astype(np.float32))

    def warm_reward_views(self, chunk: int = 256) -> int:
        """Compute the reward renderer's per-view work (features, and what each view saw of
        its scene's reward queries) for every view of every scene now, ``chunk`` views at a
        time, rather than at each view's first sample; the number of views (0 for a reward
        model without per-view work)."""
        if self._view_errors is None:
            return 0
        tab = self.tables
        for sc, st in enumerate(tab.scenes):
            views = np.arange(4 * tab.node_offset[sc], 4 * tab.node_offset[sc + 1])
            self._view_errors.warm(views, sc, Queries(st.query_src, st.query_rcv),
                                   st.query_mag, chunk)
        return int(4 * tab.node_offset[-1])

    def _context_of_global_views(self, views: np.ndarray) -> Context:
        """The context of global view ids ``views`` of one scene, any order (true poses)."""
        scene = self.tables.node_scene[views // 4]
        if (scene != scene[0]).any():
            raise ValueError(f"views {views.tolist()} are of more than one scene")
        return self._context_of_views(int(scene[0]), views)

    def context_of(self, row: int, extra_view: int | None = None) -> Context:
        """Episode ``row``'s context for an acoustic model, in scene coordinates. Its poses are
        the true ones: the reward is the simulator's, which knows where each sample was taken
        (the pose readings are in ``context_reading``). ``extra_view``: a global view id
        appended, the context as it would be after sampling there."""
        return self._context_of_views(int(self.scene[row]), self._views_of(row, extra_view))

    def _views_of(self, row: int, extra_view: int | None = None) -> np.ndarray:
        """Global view ids of episode ``row``'s samples, in order, plus ``extra_view``."""
        views = self.context[row, : self.taken[row]]
        return views if extra_view is None else np.append(views, extra_view)

    # ------------------------------------------------------------------ observation
    def pose_reading(self, rows: np.ndarray) -> np.ndarray:
        """(R, 3) the agents' pose estimates relative to their starts (x, y, theta): the raw
        reading (:meth:`raw_reading`), or with ``pose_estimate="lattice"`` the dead
        reckoning on it snapped to the action lattice."""
        if self.lattice:
            return self.pose_est[rows].copy()
        return self.raw_reading(rows)

    def raw_reading(self, rows: np.ndarray) -> np.ndarray:
        """(R, 3) x, y, theta of the agents' poses relative to their starts, plus noise."""
        tab = self.tables
        view = self.view[rows]
        d = tab.view_xy[view] - tab.view_xy[self.start_view[rows]]
        rel = np.empty((len(rows), 3))
        rel[:, :2] = np.einsum("rij,rj->ri", self.start_rot[rows], d)
        rel[:, 2] = wrap_angle(heading_theta((view - self.start_view[rows]) % 4))
        if self.noisy:
            rel += self.pose_err[rows]
        return rel

    def observe(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Observations of episodes ``rows``, fresh arrays with a leading (R,) axis."""
        tab, cfg = self.tables, self.cfg
        view = self.view[rows]
        echo = np.zeros((len(rows), *tab.echo_shape), np.float32)
        last = self.last_echo[rows]
        has = last >= 0
        if has.any():
            echo[has] = tab.echo_logmag[last[has]]
        return {
            "rgb": tab.rgb[view],
            "depth": tab.depth[view],
            "map": egocentric_crop(self.grid, rows, tab.view_cell[view], view % 4, tab.crop),
            "pose": pose_observation(self.pose_reading(rows)),
            "echo": echo,
            "time_left": ((cfg.time_budget - self.t[rows]) / cfg.time_budget
                          ).astype(np.float32)[:, None],
            "samples_left": ((cfg.sample_budget - self.taken[rows]) / cfg.sample_budget
                             ).astype(np.float32)[:, None],
        }

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Every episode's state as numpy arrays (and the per-query errors), to continue the
        episodes exactly after :meth:`load_state_dict` (training that resumes mid-episode)."""
        out: dict[str, Any] = {k: v.copy() for k, v in vars(self).items()
                               if isinstance(v, np.ndarray)}
        if self._pending:
            raise RuntimeError("deferred acoustic rewards are pending: flush_acoustic() "
                               "before saving the episodes' state")
        out["errors"] = [None if e is None else e.copy() for e in self.errors]
        out["calls"] = self.calls
        # each map cell's four channel bytes are 0 or 255: one bit each, a quarter the size
        chans = self.grid.view(np.uint8).reshape(*self.grid.shape, 4) != 0  # (B, G, 4)
        out["grid"] = (chans * np.array([1, 2, 4, 8], np.uint8)).sum(-1).astype(np.uint8)
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s arrays (same tables, config and number of episodes)."""
        bits = np.asarray(state["grid"], np.uint8)[..., None] & np.array([1, 2, 4, 8], np.uint8)
        state = {**state, "grid": np.ascontiguousarray(
            np.where(bits != 0, 255, 0).astype(np.uint8)).view(np.uint32)[..., 0]}
        for k, v in vars(self).items():
            if isinstance(v, np.ndarray):
                new = np.asarray(state[k])
                if new.shape != v.shape:
                    raise ValueError(f"episode state {k!r} is {new.shape}, this batch holds "
                                     f"{v.shape}: saved with another config or number of "
                                     "environments")
                setattr(self, k, new.astype(v.dtype, copy=True))
        self.errors = [None if e is None else np.asarray(e).copy() for e in state["errors"]]
        self.calls = int(state["calls"])
        self._chain = {(r, int(self.serial[r])): e for r, e in enumerate(self.errors)
                       if e is not None}

    # ------------------------------------------------------------------ info
    def _context_arrays(self, row: int) -> dict[str, np.ndarray]:
        c = int(self.taken[row])
        views = self.context[row, :c]
        local = views - 4 * self.tables.node_offset[self.scene[row]]
        return {"poses": np.column_stack([self.tables.view_xy[views], heading_theta(views % 4)]),
                "observed_poses": self.context_reading[row, :c].copy(),
                "echo_index": local, "view_index": local.copy(),
                "step": self.context_step[row, :c].copy()}

    def episode_info(self, row: int) -> dict[str, Any]:
        """One episode's info (see :mod:`activerir.env.environment`)."""
        tab = self.tables
        st = tab.scenes[self.scene[row]]
        view = int(self.view[row])
        rows_c, cols_c = st.coarse_shape
        err = self.errors[row]
        return {
            "scene_id": st.scene.scene_id,
            "t": int(self.t[row]),
            "node": view // 4 - int(tab.node_offset[self.scene[row]]),
            "heading": view % 4,
            "true_pose": np.array([*tab.view_xy[view], view % 4 * np.pi / 2]),
            "context": self._context_arrays(row),
            "explored_area": float(self.explored[row] * self.cell_area),
            "visit_count": int(self.visits[row, tab.view_coarse[view]]),
            "visit_counts": self.visits[row, : rows_c * cols_c].reshape(rows_c, cols_c).copy(),
            "collision": bool(self.collided[row]),
            "sample_ignored": bool(self.ignored[row]),
            "acoustic_error": None if err is None else float(err.mean()),
            "reward_components": {c: float(self.components[i, row])
                                  for i, c in enumerate(COMPONENTS)},
        }

    def info(self, rows: np.ndarray) -> dict[str, Any]:
        """Batched info: the keys of :meth:`episode_info` as arrays with a leading (R,) axis,
        contexts flattened to ``context_<key>`` and padded to N (indices -1, poses NaN;
        ``context_count`` real entries), ``visit_counts`` flat, padded to the largest scene's
        grid, and ``acoustic_error`` NaN without a model or before the first sample."""
        tab = self.tables
        views = self.context[rows]
        real = views >= 0
        vv = np.maximum(views, 0)
        local = np.where(real, views - 4 * tab.node_offset[self.scene[rows]][:, None], -1)
        poses = np.concatenate([tab.view_xy[vv], heading_theta(vv % 4)[..., None]], axis=-1)
        poses[~real] = np.nan
        reading = self.context_reading[rows].copy()
        reading[~real] = np.nan
        view = self.view[rows]
        ids = tab.scene_ids
        return {
            "scene_id": np.array(ids, dtype=object)[self.scene[rows]],
            "t": self.t[rows].copy(),
            "node": view // 4 - tab.node_offset[self.scene[rows]],
            "heading": view % 4,
            "true_pose": np.column_stack([tab.view_xy[view], heading_theta(view % 4)]),
            "context_count": self.taken[rows].copy(),
            "context_poses": poses,
            "context_observed_poses": reading,
            "context_echo_index": local,
            "context_view_index": local.copy(),
            "context_step": self.context_step[rows].copy(),
            "explored_area": self.explored[rows] * self.cell_area,
            "visit_count": self.visits[rows, tab.view_coarse[view]].astype(np.int64),
            "visit_counts": self.visits[rows].copy(),
            "collision": self.collided[rows].copy(),
            "sample_ignored": self.ignored[rows].copy(),
            "acoustic_error": self.error_mean[rows].copy(),
            "reward_components": {c: self.components[i, rows].copy()
                                  for i, c in enumerate(COMPONENTS)},
        }
