"""The renderers as acoustic models: what the environment's reward and every evaluation call.

Each class here implements :class:`activerir.data.acoustic_model.AcousticModel` (a
``spec_profile`` attribute and ``predict(context, queries) -> (K, 2, F, T)`` float32 linear
magnitudes), on the CPU and without autograd:

- :class:`FSRIRModel`: a trained FS-RIR checkpoint (``FSRIRModel.load(path)``). It keeps the
  CNN features of the last context it saw, so when a context grows by one sample (an RL
  episode) only the new sample goes through the encoders.
- :class:`NAFContextModel`: a NAF fitted on the context's echoes (source = receiver = the
  sample's pose), the paper's Fig. 4 (left) comparison; it refits only when the context changes.
- :class:`MeanEchoModel` (re-exported from :mod:`activerir.models.baselines`): the context's
  mean echo spectrogram.

Queries outside the scene can be refused: give the models the scene's floor bounds.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable, Hashable
from pathlib import Path

import numpy as np
import torch

from activerir.acoustics.spectrogram import log_mag
from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.data.scene_data import SceneData
from activerir.models.baselines import MeanEchoModel
from activerir.models.checkpoint import load_checkpoint
from activerir.models.fsrir import FSRIR, BasisDecoder, check_context, check_profile, prepare_images
from activerir.models.naf import NAFConfig, NAFModel, fit_naf
from activerir.models.sight import combine_sight, sight_parts

Bounds = tuple[float, float, float, float]


def scene_bounds(d: SceneData, margin: float = 1.0) -> Bounds:
    """(xmin, ymin, xmax, ymax) of a scene's navigation nodes, widened by ``margin`` metres."""
    lo, hi = d.nodes.min(axis=0) - margin, d.nodes.max(axis=0) + margin
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def check_inside(queries: Queries, bounds: Bounds | None) -> None:
    """ValueError naming the first query whose source or receiver lies outside ``bounds``."""
    if bounds is None:
        return
    x0, y0, x1, y1 = bounds
    for name, xy in (("source", queries.src[:, :2]), ("receiver", queries.rcv[:, :2])):
        out = (xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1)
        if out.any():
            i = int(np.argmax(out))
            at = ", ".join(f"{float(v):.3g}" for v in xy[i])
            raise ValueError(f"query {i}: {name} at ({at}) is outside the "
                             f"scene bounds (xmin, ymin, xmax, ymax) = {bounds}; query poses "
                             "in the scene the context came from")


class FSRIRModel:
    """A trained FS-RIR as an acoustic model (CPU, no autograd, features cached per sample).

    Args:
        model: the renderer (put in eval mode here).
        bounds: optional scene floor bounds; queries outside raise ValueError.
    """

    def __init__(self, model: FSRIR, bounds: Bounds | None = None,
                 cache_contexts: int = 64) -> None:
        self.model = model.eval()
        self.spec_profile = model.config.spec_profile
        self.bounds = bounds
        # per recent context (keyed by its first sample): copies of its samples (copies: a
        # caller may refill its buffers in place) and their CNN features, for prefix reuse.
        # Several, so that the B episodes of a vector env, calling in turn, each hit theirs.
        self.cache_contexts = max(1, cache_contexts)
        self._cache: OrderedDict[bytes, tuple[list[tuple[np.ndarray, ...]],
                                              dict[str, torch.Tensor]]] = OrderedDict()
        self._samples: list[tuple[np.ndarray, ...]] = []
        self._features: dict[str, torch.Tensor] | None = None
        # per distinct sample (its echo and views), for the batched errors_many
        self._by_sample: dict[bytes, dict[str, torch.Tensor]] = {}

    @classmethod
    def load(cls, path: str | Path, spec_profile: str | None = None,
             preset: str | None = None, bounds: Bounds | None = None) -> FSRIRModel:
        """From a checkpoint; ``spec_profile`` (the data's) and ``preset``, when given, must
        match the checkpoint's (ValueError naming both)."""
        return cls(load_checkpoint(path, spec_profile=spec_profile, preset=preset).model, bounds)

    def check_compatible(self, spec_profile: str) -> None:
        check_profile(self.model.config, spec_profile)

    @staticmethod
    def _sample(context: Context, i: int) -> tuple[np.ndarray, ...]:
        return (context.poses[i], context.echo_mag[i], context.rgb[i], context.depth[i])

    def _shared_prefix(self, context: Context) -> int:
        """How many leading samples ``context`` shares with the cached ones."""
        same = 0
        for i, old in enumerate(self._samples[: len(context)]):
            if not all(np.array_equal(a, b) for a, b in zip(old, self._sample(context, i),
                                                            strict=True)):
                break
            same = i + 1
        return same

    def clear_cache(self) -> None:
        """Forget the cached context features (the next call encodes every sample)."""
        self._cache.clear()
        self._by_sample.clear()
        self._samples, self._features = [], None

    @staticmethod
    def _digest(arrays: tuple[np.ndarray, ...]) -> bytes:
        h = hashlib.blake2b(digest_size=16)
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
        return h.digest()

    def _key(self, context: Context) -> bytes:
        return self._digest(self._sample(context, 0))

    def _encode(self, context: Context, rows: slice | list[int]) -> dict[str, torch.Tensor]:
        """(V, feat) CNN features per modality of the context samples ``rows``."""
        cfg = self.model.config
        echo = log_mag(torch.as_tensor(np.asarray(context.echo_mag[rows], np.float32)))
        rgbd = None
        if cfg.use_visual:
            rgbd = prepare_images(np.asarray(context.rgb[rows]), context.depth[rows],
                                  cfg.image_size, cfg.max_depth)
        return self.model.encode_features(rgbd, echo)

    def _context_features(self, context: Context) -> dict[str, torch.Tensor]:
        """CNN features (C, feat) per modality, computing only samples not cached."""
        key = self._key(context)
        self._samples, self._features = self._cache.pop(key, ([], None))
        keep = self._shared_prefix(context)
        feats = self._encode(context, slice(keep, len(context))) if keep < len(context) else {}
        if keep and self._features is not None:
            feats = {k: torch.cat([self._features[k][:keep], *([feats[k]] if feats else [])])
                     for k in self._features}
        self._samples = self._samples[:keep] + [
            tuple(np.array(a, copy=True) for a in self._sample(context, i))
            for i in range(keep, len(context))]
        self._features = feats
        self._cache[key] = (self._samples, feats)
        while len(self._cache) > self.cache_contexts:
            self._cache.popitem(last=False)  # the least recently used context
        return feats

    def _sample_features(self, context: Context) -> dict[str, torch.Tensor]:
        """(C, feat) CNN features per modality, cached per distinct sample (its frames'
        bytes): the views and echoes of a scene are a fixed table, so a batch of contexts
        that share samples encodes each once."""
        cache = self._by_sample
        # echo, rgb, depth: not the pose
        keys = [self._digest(self._sample(context, i)[1:]) for i in range(len(context))]
        first: dict[bytes, int] = {}  # each new sample's first row, in context order
        for i, k in enumerate(keys):
            if k not in cache:
                first.setdefault(k, i)
        todo = list(first.values())
        if todo:
            feats = self._encode(context, todo)
            for j, i in enumerate(todo):
                cache[keys[i]] = {m: f[j] for m, f in feats.items()}
        return {m: torch.stack([cache[k][m] for k in keys]) for m in cache[keys[0]]}

    def _check(self, context: Context, queries: Queries) -> None:
        check_context(context, self.spec_profile)
        check_inside(queries, self.bounds)

    def _log_predict(self, contexts: list[Context], features: dict[str, torch.Tensor],
                     queries: list[Queries]) -> torch.Tensor:
        """(B, K, 2, F, T) log magnitudes for B contexts (padded to the longest) and B query
        sets of one size K, the contexts' CNN ``features`` (V, feat) given in mask order."""
        b, c_max = len(contexts), max(len(c) for c in contexts)
        pose = torch.zeros(b, c_max, 3)
        mask = torch.zeros(b, c_max, dtype=torch.bool)
        for i, c in enumerate(contexts):
            pose[i, : len(c)] = torch.as_tensor(c.poses, dtype=torch.float32)
            mask[i, : len(c)] = True
        memory, pad = self.model.encode_context(None, None, pose, mask, features=features)
        q_src = torch.as_tensor(np.stack([q.src for q in queries]), dtype=torch.float32)
        q_rcv = torch.as_tensor(np.stack([q.rcv for q in queries]), dtype=torch.float32)
        sight = None
        if self.model.config.context_sight:
            h, w = np.asarray(contexts[0].depth).shape[-2:]
            depth = torch.zeros(b, c_max, h, w)  # (B, C, H, W) metres
            for i, c in enumerate(contexts):
                depth[i, : len(c)] = torch.as_tensor(np.asarray(c.depth, np.float32))
            sight = self.model.context_sight(pose, depth, mask, q_src, q_rcv)
        return self.model.decode_queries(memory, pad, pose[:, 0], q_src, q_rcv, sight, pose)

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32 linear magnitudes, one per query."""
        self._check(context, queries)
        if len(queries) == 0:
            return np.zeros((0, *self.model.config.spec_shape), dtype=np.float32)
        with torch.inference_mode():
            pred = self._log_predict([context], self._context_features(context), [queries])
            out = pred[0].numpy()
            return np.exp(out, out=out)  # (K, 2, F, T) float32; numpy's exp is the faster

    def view_errors(self, make_context: Callable[[np.ndarray], Context]) -> ViewErrors:
        """A :class:`ViewErrors` of this renderer over the views ``make_context`` builds."""
        return ViewErrors(self, make_context)

    def errors_many(self, contexts: list[Context], queries: list[Queries],
                    targets: list[np.ndarray], chunk: int = 16) -> list[np.ndarray]:
        """(K,) STFT L1 per query for each context against its target magnitudes (K, 2, F, T)
        (:func:`~activerir.env.rewards.query_errors` of :meth:`predict`, up to rounding),
        ``chunk`` contexts per batched forward pass: what a rollout's deferred acoustic
        rewards need, at a fraction of the cost of one call per context."""
        out: list[np.ndarray] = []
        with torch.inference_mode():
            for s in range(0, len(contexts), chunk):
                ctxs, qs = contexts[s: s + chunk], queries[s: s + chunk]
                gts = targets[s: s + chunk]
                for c, q in zip(ctxs, qs, strict=True):
                    self._check(c, q)
                if len({len(q) for q in qs}) != 1:  # unequal query counts: one at a time
                    out += [np.abs(self.predict(c, q) - g, dtype=np.float32).mean(
                        axis=(-3, -2, -1), dtype=np.float64) for c, q, g in zip(ctxs, qs, gts,
                                                                                  strict=True)]
                    continue
                per = [self._sample_features(c) for c in ctxs]
                feats = {m: torch.cat([f[m] for f in per]) for m in per[0]}  # mask order
                pred = self._log_predict(ctxs, feats, qs)
                gt = torch.as_tensor(np.stack(gts), dtype=torch.float32)  # (B, K, 2, F, T)
                err = (pred.exp_() - gt).abs_().flatten(2).mean(-1, dtype=torch.float64)
                out += list(err.numpy())  # (K,) each
        return out


class ViewErrors:
    """Reward errors of one FS-RIR for contexts named by the view ids of fixed tables.

    An RL environment's samples are views of a fixed table (a node and a heading, with their
    echo and RGB-D frames), and its reward asks, after every sample, for the errors on the same
    K queries of the scene. So each view's CNN features and pose, and what it saw of each query
    set's source-receiver segments (:func:`~activerir.models.sight.sight_parts`), are computed
    once and kept; a call runs the transformer over the context's tokens, decodes the K queries
    and scores them against the targets, in torch. The errors equal
    :func:`~activerir.env.rewards.query_errors` of :meth:`FSRIRModel.predict` up to float
    rounding.

    Args:
        model: the renderer.
        make_context: the :class:`Context` of an array of view ids (called only for views not
            seen before; view ids must name the same frames for the life of this object).
    """

    def __init__(self, model: FSRIRModel, make_context: Callable[[np.ndarray], Context]
                 ) -> None:
        self.model, self.make_context = model, make_context
        self._pose: dict[int, torch.Tensor] = {}  # (3,)
        self._feats: dict[int, dict[str, torch.Tensor]] = {}  # modality -> (feat,)
        self._scan: dict[int, torch.Tensor] = {}  # (W,) horizon scan
        self._queries: dict[Hashable, tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = {}
        self._sight: dict[tuple[Hashable, int], tuple[torch.Tensor, ...]] = {}

    def _add_views(self, ids: list[int]) -> None:
        """Do the per-view work (features, pose, horizon scan) of the views not done yet."""
        views = [v for v in dict.fromkeys(ids) if v not in self._feats]
        if not views:
            return
        context = self.make_context(np.asarray(views, np.int64))
        check_context(context, self.model.spec_profile)
        fsrir = self.model.model
        feats = self.model._encode(context, slice(None))
        poses = torch.as_tensor(np.asarray(context.poses), dtype=torch.float32)
        scans = None
        if fsrir.config.context_sight:
            scans = fsrir.view_scans(torch.as_tensor(np.asarray(context.depth, np.float32)))
        for j, v in enumerate(views):
            self._pose[v] = poses[j]
            self._feats[v] = {m: f[j] for m, f in feats.items()}
            if scans is not None:
                self._scan[v] = scans[j]

    def _query_set(self, key: Hashable, queries: Queries, target: np.ndarray
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        got = self._queries.get(key)
        if got is None:
            check_inside(queries, self.model.bounds)
            k = len(queries)
            spec = self.model.model.config.spec_shape
            if np.shape(target) != (k, *spec):
                raise ValueError(f"targets of shape {np.shape(target)} for {k} queries; expected "
                                 f"{(k, *spec)}")
            got = (torch.as_tensor(queries.src, dtype=torch.float32)[None],
                   torch.as_tensor(queries.rcv, dtype=torch.float32)[None],
                   torch.as_tensor(np.asarray(target, np.float32)))
            self._queries[key] = got
        return got

    def _sight_of(self, key: Hashable, views: list[int], q_src: torch.Tensor,
                  q_rcv: torch.Tensor) -> torch.Tensor:
        """(1, K, SIGHT_DIM) what the views saw of query set ``key``'s segments."""
        new = [v for v in dict.fromkeys(views) if (key, v) not in self._sight]
        if new:
            cfg = self.model.model.config
            pose = torch.stack([self._pose[v] for v in new])[None]  # (1, V, 3)
            scan = torch.stack([self._scan[v] for v in new])[None]  # (1, V, W)
            seen, free, cross = sight_parts(pose, scan, torch.ones(1, len(new), dtype=torch.bool),
                                            q_src, q_rcv, points=cfg.sight_points,
                                            max_depth=cfg.max_depth)
            for j, v in enumerate(new):
                self._sight[(key, v)] = (seen[0, ..., j], free[0, ..., j], cross[0, :, j])
        parts = [self._sight[(key, v)] for v in views]
        return combine_sight(*(torch.stack([p[i] for p in parts], dim=-1)[None]
                               for i in range(3)))

    def warm(self, views: np.ndarray, key: Hashable, queries: Queries, target: np.ndarray,
             chunk: int = 256) -> None:
        """Do the per-view work of ``views`` for query set ``key`` now, ``chunk`` at a time."""
        ids = [int(v) for v in dict.fromkeys(np.asarray(views).tolist())]
        with torch.inference_mode():
            q_src, q_rcv, _ = self._query_set(key, queries, target)
            for s in range(0, len(ids), chunk):
                part = ids[s: s + chunk]
                self._add_views(part)
                if self.model.model.config.context_sight:
                    self._sight_of(key, part, q_src, q_rcv)

    def _memory(self, ids: list[int], key: Hashable, queries: Queries, target: np.ndarray
                ) -> tuple[torch.Tensor, ...]:
        """The transformer's run over the context of view ids ``ids``: memory, padding,
        poses, the query set's tensors and the sight features (None without)."""
        if not ids:
            raise ValueError("empty context: an acoustic model needs at least one sample")
        fsrir = self.model.model
        self._add_views(ids)
        q_src, q_rcv, gt = self._query_set(key, queries, target)
        pose = torch.stack([self._pose[v] for v in ids])[None]  # (1, C, 3)
        mask = torch.ones(1, len(ids), dtype=torch.bool)
        feats = {m: torch.stack([self._feats[v][m] for v in ids]) for m in self._feats[ids[0]]}
        memory, pad = fsrir.encode_context(None, None, pose, mask, features=feats)
        sight = (self._sight_of(key, ids, q_src, q_rcv) if fsrir.config.context_sight
                 else None)
        return memory, pad, pose, q_src, q_rcv, gt, sight

    def log_predict(self, views: np.ndarray, key: Hashable, queries: Queries,
                    target: np.ndarray, out: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(K, 2, F, T) log magnitudes of the context of ``views`` on query set ``key``, and
        the set's targets (K, 2, F, T) as a tensor (what a corrector over this renderer
        needs: :class:`~activerir.models.level.LevelViewErrors`). ``out``: a contiguous
        float32 (K, 2, F, T) tensor the log magnitudes are written into and returned (the
        caller's buffer, kept from call to call: a fresh result of megabytes costs its page
        faults every time), for a renderer with a basis decoder."""
        fsrir = self.model.model
        with torch.inference_mode():
            memory, pad, pose, q_src, q_rcv, gt, sight = self._memory(
                [int(v) for v in views], key, queries, target)
            if out is not None and isinstance(fsrir.spec_decoder, BasisDecoder):
                h = fsrir.query_tokens(memory, pad, pose[:, 0], q_src, q_rcv, sight, pose)
                dec = fsrir.spec_decoder
                torch.mm(dec.coef(h[0]), dec.basis, out=out.view(len(h[0]), -1))
                return out.add_(dec.mean.view(out.shape[1:])), gt
            pred = fsrir.decode_queries(memory, pad, pose[:, 0], q_src, q_rcv, sight, pose)
            return pred[0], gt

    def errors(self, views: np.ndarray, key: Hashable, queries: Queries, target: np.ndarray
               ) -> np.ndarray:
        """(K,) float64 STFT L1 per query of the context of ``views`` (in sample order) against
        ``target`` (K, 2, F, T) linear magnitudes; ``key`` names the query set (the same key
        must always mean the same queries and targets)."""
        fsrir = self.model.model
        with torch.inference_mode():
            memory, pad, pose, q_src, q_rcv, gt, sight = self._memory(
                [int(v) for v in views], key, queries, target)
            if isinstance(fsrir.spec_decoder, BasisDecoder):  # the error without the output
                h = fsrir.query_tokens(memory, pad, pose[:, 0], q_src, q_rcv, sight, pose)
                return fsrir.spec_decoder.exp_l1(h[0], gt).numpy()
            pred = fsrir.decode_queries(memory, pad, pose[:, 0], q_src, q_rcv, sight, pose)
            err = (pred[0].exp_() - gt).abs_().flatten(1).mean(-1, dtype=torch.float64)
            return err.numpy()


class NAFContextModel:
    """A NAF fitted on each context's echoes (source = receiver = the sample's pose).

    Args:
        bounds: the scene's floor bounds (the NAF's feature grid; queries outside raise).
        config: NAF config (default: the ``cpu`` preset for ``spec_profile``).
        steps: fitting steps (default: the config's).
        seed: fitting seed.
    """

    def __init__(self, bounds: Bounds, config: NAFConfig | None = None,
                 steps: int | None = None, seed: int = 0) -> None:
        self.config = config or NAFConfig()
        self.spec_profile = self.config.spec_profile
        self.bounds = tuple(float(v) for v in bounds)
        self.steps, self.seed = steps, seed
        self._fitted: tuple[Context, NAFModel] | None = None

    @classmethod
    def for_scene(cls, d: SceneData, preset: str = "cpu", steps: int | None = None,
                  seed: int = 0) -> NAFContextModel:
        """For one scene: its bounds and spectrogram profile."""
        cfg = NAFConfig.preset_config(preset, spec_profile=d.spec_profile)
        return cls(scene_bounds(d), cfg, steps, seed)

    def fit(self, context: Context) -> NAFModel:
        """The NAF of this context (fitted once; the last context's fit is reused)."""
        if self._fitted is not None and self._fitted[0] is context:
            return self._fitted[1]
        check_context(context, self.spec_profile, views=False)
        poses = np.asarray(context.poses, dtype=np.float32)
        naf = fit_naf(poses[:, :2], poses, context.echo_mag, self.bounds,  # type: ignore[arg-type]
                      self.config, steps=self.steps, seed=self.seed)
        self._fitted = (context, naf)
        return naf

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        """(K, 2, F, T) float32 linear magnitudes from a NAF fitted on ``context``."""
        check_inside(queries, self.bounds)  # type: ignore[arg-type]
        return self.fit(context).predict(context, queries)


def resolve_renderer(spec: str) -> Path | None:
    """The file a renderer spec names, or None if there is none: ``default`` is the committed
    renderer (the level corrector over the committed FS-RIR when one is committed, else that
    FS-RIR), ``fsrir`` the committed FS-RIR alone, anything else a path."""
    from activerir.models.level import default_level
    from activerir.models.pretrained import resolve_weights

    if spec == "default" and default_level() is not None:
        return default_level()
    return resolve_weights("default" if spec == "fsrir" else spec)


def renderer_digest(spec: str) -> str | None:
    """What a renderer spec's predictions depend on, as one digest: its file's, and for a
    level corrector its base's too (so results of the corrector and of its base alone never
    pass for each other); None for a spec that names no file (``nearest``, say)."""
    from activerir.io import file_digest
    from activerir.models.level import is_level

    path = resolve_renderer(spec)
    if path is None:
        return None
    if not is_level(path):
        return file_digest(path)
    from activerir.models.level import LevelNet

    base = resolve_renderer(str(LevelNet.load(path)[1].get("base", "fsrir")))
    return f"level:{file_digest(path)}:{file_digest(base) if base is not None else '?'}"


def load_renderer(path: str | Path, spec_profile: str | None = None,
                  bounds: Bounds | None = None) -> AcousticModel:
    """An FS-RIR checkpoint, or a level corrector over the base renderer its file names."""
    from activerir.models.level import LevelCorrectedModel, LevelNet, is_level

    if is_level(path):
        net, meta = LevelNet.load(path)
        base_spec = str(meta.get("base", "fsrir"))
        base_path = resolve_renderer(base_spec)
        if base_path is None or is_level(base_path):
            raise ValueError(f"{path}: its base renderer {base_spec!r} is not an FS-RIR "
                             "checkpoint this checkout has")
        return LevelCorrectedModel(FSRIRModel.load(base_path, spec_profile=spec_profile,
                                                   bounds=bounds), net)
    return FSRIRModel.load(path, spec_profile=spec_profile, bounds=bounds)


def acoustic_model_from_spec(spec: str, spec_profile: str) -> AcousticModel:
    """The acoustic model a command line names: ``nearest`` (the nearest-echo model),
    ``default`` (the committed renderer), ``fsrir`` (the committed FS-RIR alone), an FS-RIR
    checkpoint or a level corrector (:mod:`activerir.models.level`) path; ValueError
    otherwise."""
    if spec == "nearest":
        from activerir.env.models import NearestEchoModel

        return NearestEchoModel(spec_profile=spec_profile)
    path = resolve_renderer(spec)
    if path is None:
        what = "this checkout has no committed FS-RIR weights" if spec in ("default", "fsrir") \
            else "no such renderer; expected nearest, default (the committed renderer), " \
            "fsrir (the committed FS-RIR alone) or a .pt file from activerir train-renderer " \
            "or fit-level"
        raise ValueError(f"--model {spec!r}: {what}")
    return load_renderer(path, spec_profile)


__all__ = ["FSRIRModel", "ViewErrors", "NAFContextModel", "MeanEchoModel",
           "acoustic_model_from_spec", "load_renderer", "resolve_renderer", "scene_bounds",
           "check_inside"]
