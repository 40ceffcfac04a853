"""``activerir/ActiveAcousticSampling-v0``: the active acoustic sampling task as a Gymnasium env.

:class:`ActiveAcousticSamplingEnv` runs one episode at a time on the episode-batch state
machine of :mod:`activerir.env.core` (the vector environment runs several on the same one);
its docstring describes the spaces, rewards, starts and ends in Gymnasium's sections.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from activerir.acoustics.spectrogram import LOG_EPS
from activerir.data.acoustic_model import AcousticModel
from activerir.data.scene_data import SceneData
from activerir.env.config import NUM_ACTIONS, EnvConfig, PoseNoise, RewardConfig
from activerir.env.core import OPTION_KEYS, EpisodeBatch, draw_start
from activerir.env.mapping import MAP_CHANNELS
from activerir.env.models import NearestEchoModel
from activerir.env.tables import EnvTables, build_env_tables, camera_config

#: environment variables naming the dataset a bare ``gym.make(ENV_ID)`` loads
ROOT_VAR, PROFILE_VAR = "ACTIVERIR_DATA_ROOT", "ACTIVERIR_DATA_PROFILE"
#: environment variable: 0 stops a missing dataset from being built on first use
BUILD_VAR = "ACTIVERIR_BUILD_MISSING"
ENV_ID = "activerir/ActiveAcousticSampling-v0"
POSE_BOUND = 1e3  # metres: the relative-pose box (no scene is a kilometre wide)
ECHO_HIGH = 30.0  # log-magnitude upper bound (|STFT| of a unit-amplitude RIR stays far below)


def _as_config(cls: type, value: Any, name: str) -> Any:
    if value is None or isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        known = {f.name for f in fields(cls)}
        bad = set(value) - known
        if bad:
            raise ValueError(f"unknown {name} fields {sorted(bad)}; known: {sorted(known)}")
        return cls(**value)
    raise TypeError(f"{name} must be a {cls.__name__} or a mapping of its fields, got "
                    f"{type(value).__name__}")


def resolve_config(config: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """``config`` (default :class:`EnvConfig`) with the non-None ``overrides`` applied;
    ``reward`` and ``pose_noise`` may be mappings of their fields."""
    cfg = config or EnvConfig()
    if overrides.get("reward") is not None:
        overrides["reward"] = _as_config(RewardConfig, overrides["reward"], "reward")
    if overrides.get("pose_noise") is not None:
        overrides["pose_noise"] = _as_config(PoseNoise, overrides["pose_noise"], "pose_noise")
    given = {k: v for k, v in overrides.items() if v is not None}
    return replace(cfg, **given) if given else cfg


def build_missing_default(build_missing: bool | None) -> bool:
    """``build_missing`` if given, else ``$ACTIVERIR_BUILD_MISSING`` (0/1, default 1)."""
    if build_missing is not None:
        return bool(build_missing)
    value = os.environ.get(BUILD_VAR, "1").strip().lower()
    if value not in ("0", "1", "false", "true", "no", "yes", ""):
        raise ValueError(f"${BUILD_VAR}={value!r}: expected 0 (never build a missing dataset) "
                         "or 1 (build it on first use)")
    return value not in ("0", "false", "no")


def load_scenes(split: str, profile: str | None, data_root: str | Path | None,
                scenes: Sequence[SceneData] | None, build_missing: bool | None = None
                ) -> list[SceneData]:
    """The episodes' scenes: ``scenes`` if given, else the built ``split`` under ``data_root``
    (default ``$ACTIVERIR_DATA_ROOT`` or ``data``) of ``profile`` (default
    ``$ACTIVERIR_DATA_PROFILE`` or ``cpu``), its missing or stale scenes built first unless
    ``build_missing`` (default ``$ACTIVERIR_BUILD_MISSING``, on) is off. ValueError if a
    scene's dataset profile is not ``profile``."""
    if scenes is None:
        from activerir.data.build import ensure_split

        prof: str | None = profile or os.environ.get(PROFILE_VAR, "cpu")
        root = data_root or os.environ.get(ROOT_VAR, "data")
        scenes = ensure_split(split, prof or "cpu", root, build_missing_default(build_missing),
                              log=lambda m: print(m, file=sys.stderr, flush=True),
                              switch=f"build_missing=False or {BUILD_VAR}=0")
    else:
        scenes = list(scenes)
        prof = profile
    for s in scenes:
        if not isinstance(s, SceneData):
            raise TypeError(f"scenes must be SceneData, got {type(s).__name__}")
        if prof is not None and s.dataset_profile != prof:
            raise ValueError(f"scene {s.scene_id} was built with dataset profile "
                             f"{s.dataset_profile!r} but the environment's profile is {prof!r}; "
                             f"load the {prof!r} dataset or pass profile={s.dataset_profile!r}")
    if not scenes:
        raise ValueError(f"split {split!r} has no scenes")
    return scenes


def _spec_profile(profile: str) -> str:
    from activerir.data.profiles import get_data_profile

    return get_data_profile(profile).spec_profile


def check_model(model: AcousticModel, tables: EnvTables) -> None:
    spec = tables.scenes[0].scene.spec_profile
    if getattr(model, "spec_profile", None) != spec:
        raise ValueError(f"acoustic model predicts spectrogram profile "
                         f"{getattr(model, 'spec_profile', None)!r} but the data is cut for "
                         f"{spec!r}; use a model of the {spec!r} profile")


def observation_space(tables: EnvTables, cfg: EnvConfig) -> spaces.Dict:
    # the camera's range bounds every depth frame of every split (the tables clip to it)
    max_depth = float(camera_config(tables.scenes[0].scene).max_depth)
    return _observation_space(tables.image_size, max_depth, tables.echo_shape, cfg)


def profile_observation_space(profile: str, cfg: EnvConfig) -> spaces.Dict:
    """The observation space of the scenes a dataset profile builds, before any is built:
    :func:`observation_space` of their tables."""
    from activerir.acoustics.spectrogram import get_profile
    from activerir.data.profiles import get_data_profile
    from activerir.vision.camera import CameraConfig

    prof = get_data_profile(profile)
    max_depth = float(CameraConfig(size=prof.image_size).max_depth)  # what build_scene renders
    return _observation_space(cfg.image_size or prof.image_size, max_depth,
                              tuple(get_profile(prof.spec_profile).shape), cfg)


def _observation_space(h: int, max_depth: float, echo_shape: tuple[int, ...], cfg: EnvConfig
                       ) -> spaces.Dict:
    s = cfg.map_size
    unit = spaces.Box(0.0, 1.0, (1,), np.float32)
    return spaces.Dict({
        "rgb": spaces.Box(0, 255, (h, h, 3), np.uint8),
        "depth": spaces.Box(0.0, max_depth, (h, h, 1), np.float32),
        "map": spaces.Box(0, 255, (s, s, len(MAP_CHANNELS)), np.uint8),
        "pose": spaces.Box(np.array([-POSE_BOUND, -POSE_BOUND, -1, -1], np.float32),
                           np.array([POSE_BOUND, POSE_BOUND, 1, 1], np.float32), (4,),
                           np.float32),
        # 1 below log(eps): float32 rounding of log(0 + eps) must not leave the box
        "echo": spaces.Box(float(np.log(LOG_EPS)) - 1.0, ECHO_HIGH, echo_shape, np.float32),
        "time_left": unit,
        "samples_left": unit,
    })


def check_action(action: Any) -> int:
    """The action as an int; ValueError naming it unless it is an integer in 0..5."""
    a = np.asarray(action)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer) or not 0 <= int(a) < NUM_ACTIONS:
        raise ValueError(f"action {action!r} is outside the action space Discrete(6): expected "
                         "an integer 2 * motion + sample in 0..5")
    return int(a)


def build_core(config: EnvConfig, num_envs: int, split: str, profile: str | None,
               data_root: str | Path | None, scenes: Sequence[SceneData] | None,
               tables: EnvTables | None, acoustic_model: AcousticModel | None,
               build_missing: bool | None = None
               ) -> tuple[EnvTables, AcousticModel, EpisodeBatch]:
    """The tables (loaded or given, checked against ``config``), the acoustic model (default:
    nearest echo) and the episode batch behind a single or a vector environment."""
    if tables is None:
        tables = build_env_tables(load_scenes(split, profile, data_root, scenes, build_missing),
                                  config)
    tables.check_config(config)
    model: AcousticModel = (acoustic_model if acoustic_model is not None else
                            NearestEchoModel(tables.scenes[0].scene.spec_profile))
    check_model(model, tables)
    core = EpisodeBatch(tables, config, num_envs, model if config.reward.needs_model else None)
    return tables, model, core


class SplitOnDemand:
    """A split's scenes, each loaded (built first if missing or stale) when an episode first
    reaches it, with its tables: what a bare ``gym.make(ENV_ID)`` runs on, so that the first
    observation waits for one scene, not the whole split."""

    def __init__(self, split: str, profile: str | None, data_root: str | Path | None,
                 build_missing: bool | None, cfg: EnvConfig) -> None:
        from activerir.data.build import split_scene_ids

        self.split, self.cfg = split, cfg
        self.profile = profile or os.environ.get(PROFILE_VAR, "cpu")
        self.root = data_root or os.environ.get(ROOT_VAR, "data")
        self.build_missing = build_missing_default(build_missing)
        self.scene_ids = split_scene_ids(split, self.profile)
        if not self.scene_ids:
            raise ValueError(f"split {split!r} has no scenes")
        self._tables: dict[str, EnvTables] = {}

    def tables(self, scene_id: str) -> EnvTables:
        """The tables of scene ``scene_id`` alone, its file loaded or built on first use."""
        if scene_id not in self._tables:
            from activerir.data.build import ensure_scene

            scene = ensure_scene(self.split, scene_id, self.profile, self.root,
                                 self.build_missing,
                                 log=lambda m: print(m, file=sys.stderr, flush=True),
                                 switch=f"build_missing=False or {BUILD_VAR}=0")
            self._tables[scene_id] = build_env_tables([scene], self.cfg)
        return self._tables[scene_id]


class ActiveAcousticSamplingEnv(gym.Env):
    """The active acoustic sampling task on one episode at a time.

    ## Description
    An agent with an RGB-D camera and a binaural microphone + speaker moves on a scene's
    navigation graph (1 m lattice, headings k * 90 degrees) for T steps and may sample the
    echo at its pose N times; the acoustic model built from those samples should predict the
    scene's RIRs well (Somayazulu et al., ActiveRIR, Sec. III).

    ## Action Space
    ``Discrete(6)``: ``action = 2 * motion + sample`` (see :mod:`activerir.env.config`).

    | action | motion | sample |
    |--------|--------|--------|
    | 0, 1 | MoveForward: the graph edge ahead, or stay (a collision) | Skip, Sample |
    | 2, 3 | TurnLeft: heading + 90 degrees | Skip, Sample |
    | 4, 5 | TurnRight: heading - 90 degrees | Skip, Sample |

    A sample records the echo at the pose before the move.

    ## Observation Space
    A ``Dict`` (H the image size, S the map size, (2, F, T) the echo spectrogram's shape):

    | key | shape | dtype | range | meaning |
    |-----|-------|-------|-------|---------|
    | rgb | (H, H, 3) | uint8 | 0..255 | the camera's colour image |
    | depth | (H, H, 1) | float32 | 0..camera range (m) | the camera's depth image |
    | map | (S, S, 4) | uint8 | 0 or 255 | egocentric top-down map (below) |
    | pose | (4,) | float32 | +-1e3 m, +-1 | x, y, sin, cos relative to the start |
    | echo | (2, F, T) | float32 | log(eps) - 1..30 | the echo sampled last step (below) |
    | time_left | (1,) | float32 | 0..1 | steps left / T |
    | samples_left | (1,) | float32 | 0..1 | samples left / N |

    ``map`` is built only from the depth frames seen so far; its channels are occupied,
    explored, visited by the agent and sampled there, the agent at pixel (S/2, S/2) facing
    row 0. ``pose`` is never in scene coordinates. ``echo`` is the log-magnitude spectrogram
    of the echo sampled at the previous step, zeros otherwise (pre-emptive sampling).

    ## Rewards
    ``r = lA * rA + lV * rV + lN * rN``, plus ``lF * rF`` on the last step
    (:class:`~activerir.env.config.RewardConfig`): rA the drop of the acoustic model's STFT L1
    on fixed queries when a sample is taken, rV the relative growth of the explored area, rN
    ``1 / sqrt(visits)`` of the agent's 1 m cell, rF minus the final error.

    ## Starting State
    Drawn from ``self.np_random`` (seed it with ``reset(seed=...)``): a scene uniform over the
    split, a graph node uniform over the scene, a heading uniform over the four. ``options``
    may pin any of them: ``{"scene_id": ..., "node": ..., "heading": 0..3}``. Without
    ``scenes`` or ``tables`` the environment loads the split's scenes as episodes reach them,
    building a missing or stale one first (one line on stderr says which): the first reset
    waits for one scene, not the whole split; the same seed gives the same episode either way.

    ## Episode End
    Truncated after T = ``time_budget`` steps (``truncated=True``); never terminated (a spent
    sample budget only turns Sample into Skip, reported as ``info["sample_ignored"]``).
    ``step`` after the end, or before ``reset``, is a RuntimeError.

    ## Info
    After ``reset`` and every ``step``: ``scene_id``; ``t``; ``node`` and ``heading`` (the true
    graph pose), ``true_pose`` (x, y, theta in scene coordinates: for analysis, not for
    policies); ``context`` = {``poses`` (C, 3) true scene poses, ``observed_poses`` (C, 3) the
    pose readings at the samples, ``echo_index`` and ``view_index`` (C,) indices into the
    scene's ``echo.reshape(-1, 2, L)`` and ``rgb.reshape(-1, H, W, 3)`` (both
    ``node * 4 + heading``), ``step`` (C,) when each was taken}; ``explored_area`` (m^2);
    ``visit_count`` (this cell's) and ``visit_counts`` (the scene's 1 m grid); ``collision``;
    ``sample_ignored`` (Sample asked with the budget spent); ``acoustic_error`` (the reward's
    L_t on its fixed training-pool queries, None without a model or before the first sample);
    ``reward_components`` (unweighted, see :class:`~activerir.env.config.RewardConfig`).

    ## Arguments
        split: the dataset split to draw scenes from (ignored when ``scenes`` is given).
        profile: the dataset profile (tiny, cpu, paper); scenes of another profile are refused.
        data_root: folder of built datasets (default ``$ACTIVERIR_DATA_ROOT`` or ``data``).
        build_missing: build the split's missing or stale scenes on first use, with a progress
            bar (default ``$ACTIVERIR_BUILD_MISSING``, on: 0 turns it off, and a missing
            dataset is an error saying how to build it).
        scenes: the scenes themselves (beats loading ``split``).
        time_budget, sample_budget: T and N.
        reward: a :class:`RewardConfig` or a mapping of its fields (weights, scope, scale).
        image_size: RGB-D size in pixels (default: the dataset's).
        map_size: side of the map crop in cells.
        pose_noise: a :class:`PoseNoise` or a mapping of its fields (default off).
        acoustic_model: the model of the acoustic reward (default :class:`NearestEchoModel`).
        config: a base :class:`EnvConfig`; the arguments above override its fields.
        render_mode: None or ``"rgb_array"``.
        tables: precomputed :class:`EnvTables` to share between environments of one config
            (beats loading scenes; they must have been built for this config's geometry).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, split: str = "train", profile: str | None = None, *,
                 data_root: str | Path | None = None, build_missing: bool | None = None,
                 scenes: Sequence[SceneData] | None = None,
                 time_budget: int | None = None, sample_budget: int | None = None,
                 reward: RewardConfig | Mapping[str, Any] | None = None,
                 image_size: int | None = None, map_size: int | None = None,
                 pose_noise: PoseNoise | Mapping[str, Any] | None = None,
                 acoustic_model: AcousticModel | None = None, config: EnvConfig | None = None,
                 render_mode: str | None = None, tables: EnvTables | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.render_mode = render_mode
        self.config = resolve_config(config, time_budget=time_budget,
                                     sample_budget=sample_budget, reward=reward,
                                     image_size=image_size, map_size=map_size,
                                     pose_noise=pose_noise)
        self.split = split
        self._on_demand: SplitOnDemand | None = None
        if scenes is None and tables is None:
            self._on_demand = SplitOnDemand(split, profile, data_root, build_missing,
                                            self.config)
            prof = self._on_demand.profile
            self.acoustic_model = (acoustic_model if acoustic_model is not None else
                                   NearestEchoModel(_spec_profile(prof)))
            if getattr(self.acoustic_model, "spec_profile", None) != _spec_profile(prof):
                raise ValueError(f"acoustic model predicts spectrogram profile "
                                 f"{getattr(self.acoustic_model, 'spec_profile', None)!r} but "
                                 f"the {prof} data is cut for {_spec_profile(prof)!r}; use a "
                                 "model of that profile")
            self.tables: EnvTables | None = None
            self.core: EpisodeBatch | None = None
            self._cores: dict[str, EpisodeBatch] = {}
            self.observation_space = profile_observation_space(prof, self.config)
        else:
            self.tables, self.acoustic_model, self.core = build_core(
                self.config, 1, split, profile, data_root, scenes, tables, acoustic_model,
                build_missing)
            self.observation_space = observation_space(self.tables, self.config)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._row = np.zeros(1, np.int64)
        self._over = False

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        if self._on_demand is not None:
            options = self._scene_on_demand(options)
        core = self._batch()
        start = draw_start(self.np_random, core.tables, self.config, options)
        core.reset(self._row, [start])
        self._over = False
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                         dict[str, Any]]:
        a = check_action(action)
        if self.core is None or not self.core.started[0]:
            raise RuntimeError("step() called before reset(); call reset() first")
        if self._over:
            raise RuntimeError(f"the episode is over (truncated after T="
                               f"{self.config.time_budget} steps); call reset() to start another")
        reward = float(self.core.step(self._row, np.array([a]))[0])
        truncated = bool(self.core.t[0] >= self.config.time_budget)
        self._over = truncated
        return self._observation(), reward, False, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        if self.core is None:
            raise RuntimeError("render() called before reset(); call reset() first")
        from activerir.env.render import render_frame

        return render_frame(self.core, 0)

    def close(self) -> None:
        pass  # nothing to release; repeated calls are fine

    # ------------------------------------------------------------------ helpers
    @property
    def scene_ids(self) -> list[str]:
        """The scenes episodes may start in (the whole split, built or not)."""
        if self._on_demand is not None:
            return list(self._on_demand.scene_ids)
        return self._batch().tables.scene_ids

    def _batch(self) -> EpisodeBatch:
        """The episode batch of the current scene (RuntimeError before the first reset of an
        environment that loads its scenes as episodes reach them)."""
        if self.core is None:
            raise RuntimeError("no episode yet: call reset() first")
        return self.core

    def _scene_on_demand(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """Draw the episode's scene as :func:`draw_start` does (uniform over the split, from
        ``self.np_random``), load or build it, and switch the tables and the episode batch to
        it; returns ``options`` with the scene pinned, for draw_start to draw the rest."""
        options = dict(options or {})
        unknown = set(options) - set(OPTION_KEYS)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; expected any of "
                             f"{list(OPTION_KEYS)}")
        ids = self._on_demand.scene_ids  # type: ignore[union-attr]
        if options.get("scene_id") is None:
            options["scene_id"] = ids[int(self.np_random.integers(len(ids)))]
        elif str(options["scene_id"]) not in ids:
            raise ValueError(f"unknown scene id {options['scene_id']!r}; available: "
                             f"{', '.join(ids)}")
        scene_id = str(options["scene_id"])
        if scene_id not in self._cores:  # one episode batch per scene: its caches are kept
            tables = self._on_demand.tables(scene_id)  # type: ignore[union-attr]
            model = self.acoustic_model if self.config.reward.needs_model else None
            self._cores[scene_id] = EpisodeBatch(tables, self.config, 1, model)
        self.core = self._cores[scene_id]
        self.tables = self.core.tables
        return options

    def _observation(self) -> dict[str, np.ndarray]:
        return {k: v[0] for k, v in self._batch().observe(self._row).items()}

    def _info(self) -> dict[str, Any]:
        return self._batch().episode_info(0)
