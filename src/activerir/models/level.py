"""A level corrector over any acoustic model: per-query gains on time-frequency cells.

What the renderer gets wrong after the first reflections is mostly the *level* of the late
field at a given source-receiver pair (which rooms they are in, how absorbing, how coupled),
not the shape of the tail: scaling its prediction by one gain per query, ear and frame band,
taken from the ground truth, roughly halves its error after 30 ms. This module predicts such
gains from what the context says, with nothing privileged:

- the base model's own prediction, as log mean magnitudes on a grid of cells (frame bands of
  15.5, 31, 62, 124 and 248 ms edges by four frequency bands, :class:`CellGrid`);
- the echoes' cell levels (monostatic: each says how live the room around its pose is, and how
  fast it decays), nearest to the query's source and receiver and kernel-weighted around each,
  with the distances that tell how far those measurements are, and weighted over the echoes
  whose views saw the source or receiver free (echoes taken in its room);
- the source-receiver geometry: distance and the direction of the source in the listener's
  frame (which ear faces it);
- with ``routes`` (level-cpu v2 on): the echoes whose views saw both source and receiver free
  (the room the two share, when they share one), and the route sound takes between them
  through the space the views saw free (:mod:`activerir.models.freespace`: how far round a
  wall the late field has to go).

An early head (``early_frames``, level-cpu v2 on) adds a gain per frequency bin over the first
31 ms, where the direct sound and the first reflections make the spectrum finer than four
bands; it is fitted after the cells, on the low-noise targets only.

A small MLP (:class:`LevelNet`) maps these to the log ratio of the true cell level to the
predicted one; :class:`LevelCorrectedModel` multiplies the base prediction by the predicted
gains (piecewise constant over the cells), implementing the same ``AcousticModel`` protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from activerir.acoustics.spectrogram import SpecProfile, get_profile
from activerir.data.acoustic_model import AcousticModel, Context, Queries
from activerir.models.freespace import RES_M

#: frame-band edges in milliseconds (the last band runs to the end)
TIME_EDGES_MS = (0.0, 15.5, 31.0, 62.0, 124.0, 248.0)
#: frequency-band edges in Hz (the last band runs to Nyquist)
FREQ_EDGES_HZ = (0.0, 500.0, 1500.0, 4000.0)
#: width (m) of the Gaussian kernel that averages the echoes around a source or receiver
KERNEL_M = 1.5
#: width (m) of the kernel over the echoes whose views saw the source or receiver
ROOM_KERNEL_M = 3.0
#: depth (m) a view's misses read as (the camera's range)
SIGHT_MAX_DEPTH = 10.0
_EPS = 1e-6
LEVEL_FORMAT_VERSION = 2  # 2: the features of the echoes whose views saw the query
#: frames an early head corrects bin by bin (31 ms: the direct sound, first reflections)
EARLY_FRAMES = 4
#: the route search's floor grid cell (m) unless a corrector's config says otherwise
ROUTE_RES_M = RES_M
#: the committed corrector's file name under the weights folder
LEVEL_WEIGHTS_NAME = "level-cpu.pt"


#: per grid: its pooling matrices (CellGrid.levels), and per grid and first band its
#: interpolation matrices as tensors (CellGrid.interpolate)
_POOLS: dict[object, tuple[torch.Tensor, torch.Tensor]] = {}
_INTERPS: dict[object, tuple[torch.Tensor, torch.Tensor]] = {}


def _interp_tensors(grid: CellGrid, first_band: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(F, nf) and (nt - first_band, T) tensors of ``grid.interp_matrices(first_band)``."""
    key = (grid, first_band)
    if key not in _INTERPS:
        f_w, t_w = grid.interp_matrices(first_band)
        _INTERPS[key] = torch.from_numpy(f_w), torch.from_numpy(t_w.T.copy())
    return _INTERPS[key]


@dataclass(frozen=True)
class CellGrid:
    """Frame and frequency bin edges of the cells (each tuple ends at the axis length)."""

    t_edges: tuple[int, ...]
    f_edges: tuple[int, ...]

    @classmethod
    def for_profile(cls, profile: str | SpecProfile, sample_rate: int = 16_000) -> CellGrid:
        p = get_profile(profile)
        frame_ms = 1000.0 * p.hop / sample_rate
        t = sorted({min(p.n_frames, round(ms / frame_ms)) for ms in TIME_EDGES_MS} |
                   {p.n_frames})
        hz_per_bin = sample_rate / p.n_fft
        f = sorted({min(p.n_freq, round(hz / hz_per_bin)) for hz in FREQ_EDGES_HZ} |
                   {p.n_freq})
        return cls(tuple(t), tuple(f))

    @property
    def shape(self) -> tuple[int, int]:
        """(frequency bands, frame bands)."""
        return len(self.f_edges) - 1, len(self.t_edges) - 1

    def levels(self, mag: np.ndarray) -> np.ndarray:
        """(..., F, T) linear magnitudes -> (..., nf, nt) log mean magnitude per cell."""
        mag = np.asarray(mag, dtype=np.float32)
        lead, (n_f, n_t) = mag.shape[:-2], mag.shape[-2:]
        if (n_f, n_t) != (self.f_edges[-1], self.t_edges[-1]):
            raise ValueError(f"a (..., {self.f_edges[-1]}, {self.t_edges[-1]}) magnitude "
                             f"expected, not {mag.shape}")
        pool_f, pool_t = self._pool_matrices()
        # mean over each cell's bins, then over its frames: two matrix products (a reduceat
        # costs several times as much), in torch (its thread setting; numpy's BLAS starts
        # threads of its own), the bins first (a tall product over the frames is slow)
        with torch.inference_mode():
            flat = torch.from_numpy(np.ascontiguousarray(mag)).view(-1, n_f, n_t)
            cells = torch.matmul(pool_f, flat) @ pool_t  # (N, nf, nt)
            return np.log(cells.numpy() + _EPS).reshape(*lead, *self.shape)

    def _pool_matrices(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(nf, F) and (T, nt) float32 matrices of the means over each cell's bins, frames."""
        cached = _POOLS.get(self)
        if cached is None:
            mats = []
            for edges in (self.f_edges, self.t_edges):
                m = np.zeros((edges[-1], len(edges) - 1), np.float32)
                for j, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
                    m[a:b, j] = 1.0 / (b - a)
                mats.append(m)
            cached = _POOLS[self] = (torch.from_numpy(mats[0].T.copy()), torch.from_numpy(mats[1]))
        return cached

    def expand(self, cells: np.ndarray) -> np.ndarray:
        """(..., nf, nt) -> (..., F, T), each cell's value repeated over its bins."""
        out = np.repeat(cells, np.diff(self.f_edges), axis=-2)
        return np.repeat(out, np.diff(self.t_edges), axis=-1)

    def interpolate(self, cells: np.ndarray, first_band: int = 0) -> np.ndarray:
        """(..., nf, nt) -> (..., F, T), linear between the cells' centres (held beyond the
        outer ones), so that gains bend the decay smoothly instead of in steps. Frames before
        frame band ``first_band`` get 0."""
        cells = np.asarray(cells, np.float32)
        with torch.inference_mode():
            return self.interpolate_torch(torch.from_numpy(cells), first_band).numpy()

    def interpolate_torch(self, cells: torch.Tensor, first_band: int = 0,
                          out: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`interpolate` of a float32 tensor, in torch; ``out``: a contiguous float32
        tensor of the result's shape to write it into (a caller's buffer: a fresh result of
        megabytes costs its page faults on every call)."""
        f_w, t_wt = _interp_tensors(self, first_band)
        lead = cells.shape[:-2]
        flat = cells[..., first_band:].reshape(-1, *cells.shape[-2:-1], t_wt.shape[0])
        shape = (*lead, f_w.shape[0], t_wt.shape[1])
        dest = None if out is None else out.view(len(flat), *shape[-2:])
        res = torch.matmul(f_w.expand(len(flat), -1, -1), flat @ t_wt, out=dest)  # frames first
        return res.view(shape)

    def interp_matrices(self, first_band: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The two float32 matrices of :meth:`interpolate`: (F, nf) over frequency and
        (T, nt - first_band) over frames."""
        fc = (np.asarray(self.f_edges[:-1]) + np.asarray(self.f_edges[1:]) - 1) / 2.0
        tc = (np.asarray(self.t_edges[:-1]) + np.asarray(self.t_edges[1:]) - 1) / 2.0
        tc[first_band] = self.t_edges[first_band]  # start at the band's first frame
        f_w = _interp_matrix(fc, self.f_edges[-1])  # (F, nf)
        t_w = _interp_matrix(tc[first_band:], self.t_edges[-1])  # (T, nt - first)
        t_w[: self.t_edges[first_band]] = 0.0
        return f_w.astype(np.float32), t_w.astype(np.float32)


def _interp_matrix(centres: np.ndarray, n: int) -> np.ndarray:
    """(n, len(centres)) weights of linear interpolation at 0..n-1 between ``centres``."""
    eye = np.eye(len(centres))
    return np.stack([np.interp(np.arange(n), centres, row) for row in eye], axis=1)


def level_features(grid: CellGrid, context: Context, queries: Queries,
                   base_levels: np.ndarray, routes: bool = False,
                   route_res: float = ROUTE_RES_M) -> np.ndarray:
    """(K, D) float32 features of each query (see the module docstring).

    ``base_levels``: (K, 2, nf, nt) cell levels of the base model's prediction. ``routes``:
    add the echoes whose views saw both source and receiver, and the route through the space
    the views saw free (:func:`~activerir.models.freespace.route_features`, on a floor grid of
    ``route_res`` m cells).
    """
    from activerir.models.freespace import route_features
    from activerir.models.sight import horizon_scan

    echo = echo_cells(grid, context.echo_mag)
    scan = horizon_scan(torch.as_tensor(context.depth, dtype=torch.float32), SIGHT_MAX_DEPTH)
    points = np.concatenate([queries.src[:, :2], queries.rcv[:, :2]])
    seen = _seen_free(context.poses, scan.numpy(), points)  # (2K, C)
    sight = _sight_features(context.poses, scan, queries)
    route = (route_features(context.poses, scan.numpy(), queries.src, queries.rcv, route_res)
             if routes else None)
    return assemble_features(echo, context.poses, seen, sight, queries, base_levels, route)


def echo_cells(grid: CellGrid, echo_mag: np.ndarray) -> np.ndarray:
    """(C, nf * nt) the echoes' cell levels, the two ears averaged (a per-sample quantity)."""
    return grid.levels(echo_mag).mean(axis=1).reshape(len(echo_mag), -1)


def assemble_features(echo: np.ndarray, poses: np.ndarray, seen: np.ndarray,
                      sight: np.ndarray, queries: Queries, base_levels: np.ndarray,
                      route: np.ndarray | None = None) -> np.ndarray:
    """:func:`level_features` from its per-sample parts: the echoes' cell levels ``echo``
    (C, cells, :func:`echo_cells`), the poses (C, 3), which views saw each source and then
    each receiver free ``seen`` (2K, C, :func:`_seen_free`), the segment sight (K, 4) and,
    for a corrector with routes, the route features (K, 3): then the echoes whose views saw
    both source and receiver (the room the two share) are added too."""
    k = len(queries)
    pxy = np.asarray(poses)[:, :2]
    src, rcv = queries.src[:, :2], queries.rcv[:, :2]
    mean = echo.mean(0)
    parts = [base_levels.reshape(k, -1), np.broadcast_to(mean, (k, echo.shape[1]))]
    dists = [np.linalg.norm(at[:, None] - pxy[None], axis=-1) for at in (src, rcv)]  # (K, C)
    for d in dists:
        near = d.argmin(axis=1)
        w = np.exp(-0.5 * (d / KERNEL_M) ** 2)
        wsum = w.sum(axis=1, keepdims=True)
        kernel = (w @ echo) / (wsum + _EPS)
        # where no echo is near, fall back to the context mean
        lam = wsum / (wsum + 0.5)
        kernel = lam * kernel + (1 - lam) * mean
        parts += [echo[near], kernel, d.min(axis=1, keepdims=True), np.log(wsum + _EPS)]
    # the same, over the echoes whose view saw the point free (taken in its room, in sight)
    for j, d in enumerate(dists):
        w = seen[j * k:(j + 1) * k] * np.exp(-0.5 * (d / ROOM_KERNEL_M) ** 2)
        wsum = w.sum(axis=1, keepdims=True)
        lam = wsum / (wsum + 0.5)
        room = lam * (w @ echo) / (wsum + _EPS) + (1 - lam) * mean
        parts += [room, np.log(wsum + _EPS)]
    parts.append(sight)
    delta = src - rcv
    dist = np.linalg.norm(delta, axis=1, keepdims=True)
    # the source's direction in the listener's frame: cos (ahead), sin (to the left)
    ang = np.arctan2(src[:, 1:2] - rcv[:, 1:2], src[:, 0:1] - rcv[:, 0:1]) - queries.rcv[:, 2:3]
    parts += [dist, np.log(dist + 0.25), 1.0 / (dist + 0.25), np.cos(ang), np.sin(ang),
              np.full((k, 1), np.log(len(echo)))]
    if route is not None:
        both = seen[:k] * seen[k:]  # (K, C) views that saw source and receiver free
        count = both.sum(axis=1, keepdims=True)
        lam = count / (count + 0.5)
        shared = lam * (both @ echo) / (count + _EPS) + (1 - lam) * mean
        parts += [np.log1p(count), (count > 0).astype(np.float32), shared, route]
    return np.concatenate([np.asarray(p, np.float32) for p in parts], axis=1)


def _seen_free(poses: np.ndarray, scan: np.ndarray, points: np.ndarray, margin: float = 0.3,
               fov_deg: float = 90.0) -> np.ndarray:
    """(P, C) 1.0 where view c (pose (C, 3), its horizon depth ``scan``, (C, W)) saw point p
    (ear height) in front of the surface it hit: the point is in the room the view looked
    into, in sight of its pose. Each column depends on its view alone."""
    w = scan.shape[1]
    half = np.tan(np.radians(fov_deg) / 2.0)
    poses = np.asarray(poses)
    th = poses[:, 2]
    d = np.asarray(points, np.float64)[:, None, :2] - poses[None, :, :2]  # (P, C, 2)
    z = d[..., 0] * np.cos(th) + d[..., 1] * np.sin(th)  # along the optical axis
    right = d[..., 0] * np.sin(th) - d[..., 1] * np.cos(th)
    slope = right / np.maximum(z, 1e-6)
    col = np.clip(np.floor((slope / half + 1.0) * (w / 2.0)), 0, w - 1).astype(np.int64)
    surface = scan[np.arange(len(poses))[None], col]  # (P, C)
    seen = (z > 0.05) & (np.abs(slope) < half) & (z < surface - margin)
    return seen.astype(np.float32)


#: points sampled along each source-receiver segment for its sight features
SIGHT_POINTS = 8


def _sight_features(poses: np.ndarray, scan: torch.Tensor, queries: Queries) -> np.ndarray:
    """(K, 4) what the views (poses (C, 3), horizon depth ``scan``, (C, W)) saw of the
    source-receiver segment (:func:`~activerir.models.sight.segment_sight`)."""
    from activerir.models.sight import segment_sight

    pose = torch.as_tensor(np.asarray(poses), dtype=torch.float32)[None]
    mask = torch.ones(1, len(pose[0]), dtype=torch.bool)
    src = torch.as_tensor(queries.src[:, :2], dtype=torch.float32)
    rcv = torch.as_tensor(queries.rcv, dtype=torch.float32)
    return segment_sight(pose, scan[None], mask, src[None], rcv[None],
                         points=SIGHT_POINTS)[0].numpy()


@dataclass(frozen=True)
class LevelConfig:
    """The corrector's network and its training."""

    hidden: int = 512  # width of the two hidden layers
    epochs: int = 40  # passes over the training examples
    batch: int = 512  # examples per step
    lr: float = 2e-3  # Adam learning rate (cosine to zero)
    weight_decay: float = 1e-4  # AdamW weight decay
    max_gain: float = 3.0  # |log gain| is capped here (a factor of 20)
    first_band: int = 2  # frame bands before this one are left to the base (0: correct all)
    seed: int = 0  # initialisation and shuffling
    routes: bool = False  # features of the shared room and the route (level-cpu v2 on)
    early_frames: int = 0  # first frames also given a gain per frequency bin (an early head)
    early_epochs: int = 10  # the early head's passes over the low-noise examples
    early_split: int = 0  # frames from this one on get a second early head (0: one head)
    route_res: float = ROUTE_RES_M  # the route search's floor grid cell (m; level-cpu v2 0.25)


class LevelNet(nn.Module):
    """Standardised features -> (2, nf, nt) log gains, capped at ``max_gain``."""

    def __init__(self, in_dim: int, grid: CellGrid, config: LevelConfig) -> None:
        super().__init__()
        nf, nt = grid.shape
        self.grid, self.config, self.in_dim = grid, config, in_dim
        self.register_buffer("mu", torch.zeros(in_dim))
        self.register_buffer("sd", torch.ones(in_dim))
        h = config.hidden
        self.net = nn.Sequential(nn.Linear(in_dim, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU(),
                                 nn.Linear(h, 2 * nf * nt))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)
        self.early: nn.Module | None = None
        self.early_late: nn.Module | None = None  # frames from early_split on, if split
        split = config.early_split
        if config.early_frames:  # (2, F, early_frames) gains per bin, on top of the cells'
            if not 0 <= split < config.early_frames:
                raise ValueError(f"early_split {split}: expected 0 (one head) or a frame "
                                 f"before early_frames {config.early_frames}")
            self.early = _head(in_dim, h, 2 * grid.f_edges[-1] * (split or config.early_frames))
            if split:
                self.early_late = _head(in_dim, h,
                                        2 * grid.f_edges[-1] * (config.early_frames - split))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, D) -> (B, 2, nf, nt)
        nf, nt = self.grid.shape
        g = self.net((x - self.mu) / self.sd)
        g = self.config.max_gain * torch.tanh(g / self.config.max_gain)
        g = g.view(-1, 2, nf, nt)
        if self.config.first_band:  # the bands left to the base get no gain
            g = torch.cat([torch.zeros_like(g[..., :self.config.first_band]),
                           g[..., self.config.first_band:]], dim=-1)
        return g

    def early_gains(self, x: torch.Tensor) -> torch.Tensor:
        """(B, D) -> (B, 2, F, early_frames) log gains of the early head (its second head's
        frames from ``early_split`` on), capped as the cells' (all zero for a net without
        one)."""
        e = self.config.early_frames
        if self.early is None:
            return x.new_zeros(len(x), 2, self.grid.f_edges[-1], e)
        z = (x - self.mu) / self.sd
        n_f, split = self.grid.f_edges[-1], self.config.early_split
        g = self.early(z).view(len(x), 2, n_f, split or e)
        if self.early_late is not None:
            g = torch.cat([g, self.early_late(z).view(len(x), 2, n_f, e - split)], dim=-1)
        return self.config.max_gain * torch.tanh(g / self.config.max_gain)

    def save(self, path: str | Path, meta: dict[str, object]) -> Path:
        from activerir.io import atomic_path

        # the weight matrices in half precision (half the file; :meth:`round_weights` first
        # makes the net in memory the one the file holds), the biases and scalers in full
        state = {k: v.half() if k.endswith(".weight") else v
                 for k, v in self.state_dict().items()}
        payload = {"format_version": LEVEL_FORMAT_VERSION, "kind": "level-corrector",
                   "in_dim": self.in_dim, "grid": asdict(self.grid),
                   "config": asdict(self.config), "state": state, "meta": meta}
        with atomic_path(path, suffix=".pt") as tmp:
            torch.save(payload, tmp)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> tuple[LevelNet, dict[str, object]]:
        p = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(p, dict) or p.get("kind") != "level-corrector":
            raise ValueError(f"{path}: not a level-corrector checkpoint")
        if p.get("format_version") != LEVEL_FORMAT_VERSION:
            raise ValueError(f"{path}: level-corrector format {p.get('format_version')}, "
                             f"expected {LEVEL_FORMAT_VERSION}; refit it")
        g = p["grid"]
        net = cls(p["in_dim"], CellGrid(tuple(g["t_edges"]), tuple(g["f_edges"])),
                  LevelConfig(**p["config"]))
        net.load_state_dict({k: v.float() if v.is_floating_point() else v
                             for k, v in p["state"].items()})
        return net.eval(), p["meta"]

    def round_weights(self) -> LevelNet:
        """Round the weight matrices to half precision, as :meth:`save` stores them."""
        with torch.no_grad():
            for name, v in self.named_parameters():
                if name.endswith(".weight"):
                    v.copy_(v.half().float())
        return self


def _head(in_dim: int, hidden: int, out: int) -> nn.Sequential:
    """An early head's MLP, starting at no gain."""
    head = nn.Sequential(nn.Linear(in_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden),
                         nn.SiLU(), nn.Linear(hidden, out))
    nn.init.zeros_(head[-1].weight)
    nn.init.zeros_(head[-1].bias)
    return head


def default_level() -> Path | None:
    """The committed level corrector (over the committed FS-RIR), or None."""
    from activerir.models.pretrained import ASSETS

    path = ASSETS / LEVEL_WEIGHTS_NAME
    return path if path.exists() else None


def is_level(path: str | Path) -> bool:
    """True if ``path`` is a level-corrector checkpoint (not an FS-RIR one)."""
    p = Path(path)
    if not p.is_file():
        return False
    try:
        payload = torch.load(p, map_location="cpu", weights_only=False)
    except Exception:  # not a torch file: the caller's FS-RIR loader names what is wrong
        return False
    return isinstance(payload, dict) and payload.get("kind") == "level-corrector"


class LevelCorrectedModel:
    """``base`` with its predictions scaled by a :class:`LevelNet`'s gains per query."""

    def __init__(self, base: AcousticModel, net: LevelNet) -> None:
        self.base, self.net = base, net
        self.spec_profile = base.spec_profile
        self.grid = net.grid

    def gains(self, context: Context, queries: Queries, base: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Log gains for the base prediction ``base``: (K, 2, nf, nt) of the cells and
        (K, 2, F, early_frames) of the early head, per bin, on top of them."""
        cfg = self.net.config
        x = level_features(self.grid, context, queries, self.grid.levels(base),
                           routes=cfg.routes, route_res=cfg.route_res)
        with torch.no_grad():
            xt = torch.from_numpy(x)
            return self.net(xt).numpy(), self.net.early_gains(xt).numpy()

    def predict(self, context: Context, queries: Queries) -> np.ndarray:
        base = np.asarray(self.base.predict(context, queries), np.float32)
        g, early = self.gains(context, queries, base)
        gain = self.grid.interpolate(g, self.net.config.first_band)
        gain[..., :early.shape[-1]] += early
        np.exp(gain, out=gain)
        gain *= base
        return gain  # float32, as base

    def view_errors(self, make_context: Callable[[np.ndarray], Context]) -> LevelViewErrors:
        """A :class:`LevelViewErrors` over the views ``make_context`` builds (the RL reward's
        per-step path); ValueError if the base model has no view path of its own."""
        return LevelViewErrors(self, make_context)

    def __getattr__(self, name: str):  # bounds, check_compatible, ... of the base model
        if name in ("base", "net", "grid", "spec_profile"):
            raise AttributeError(name)
        if name == "errors_many":  # would bypass the gains
            raise AttributeError(name)
        return getattr(self.base, name)


class LevelViewErrors:
    """Reward errors of a :class:`LevelCorrectedModel` for contexts named by view ids.

    As :class:`~activerir.models.acoustic.ViewErrors` for an FS-RIR: the per-view parts of the
    corrector's features (each echo's cell levels, its pose and horizon scan) and the per-view,
    per-query-set parts (whether the view saw each source and receiver free, what it saw of
    each source-receiver segment) are computed once and kept; a call assembles the features of
    the context's views, runs the MLP and scores the corrected base prediction. The errors
    equal :func:`~activerir.env.rewards.query_errors` of :meth:`LevelCorrectedModel.predict`
    up to float rounding.
    """

    def __init__(self, model: LevelCorrectedModel,
                 make_context: Callable[[np.ndarray], Context]) -> None:
        if not hasattr(type(model.base), "view_errors"):
            raise ValueError(f"the corrector's base model ({type(model.base).__name__}) has no "
                             "per-view path; call predict instead")
        self.model, self.make_context = model, make_context
        self.base = model.base.view_errors(make_context)
        self._echo: dict[int, np.ndarray] = {}  # (cells,)
        self._pose: dict[int, np.ndarray] = {}  # (3,)
        self._scan: dict[int, torch.Tensor] = {}  # (W,)
        self._seen: dict[tuple[Hashable, int], np.ndarray] = {}  # (2K,)
        self._parts: dict[tuple[Hashable, int], tuple[torch.Tensor, ...]] = {}
        # the base's log prediction and the gains: buffers reused from call to call
        self._log: torch.Tensor | None = None
        self._gain: torch.Tensor | None = None

    def _add_views(self, ids: list[int]) -> None:
        from activerir.models.sight import horizon_scan

        views = [v for v in dict.fromkeys(ids) if v not in self._echo]
        if not views:
            return
        context = self.make_context(np.asarray(views, np.int64))
        echo = echo_cells(self.model.grid, context.echo_mag)
        scan = horizon_scan(torch.as_tensor(context.depth, dtype=torch.float32),
                            SIGHT_MAX_DEPTH)
        for j, v in enumerate(views):
            self._echo[v], self._pose[v], self._scan[v] = echo[j], context.poses[j], scan[j]

    def _query_parts(self, key: Hashable, queries: Queries, views: list[int]) -> None:
        """The per-view parts of query set ``key`` for the views not done yet."""
        from activerir.models.sight import sight_parts

        new = [v for v in dict.fromkeys(views) if (key, v) not in self._seen]
        if not new:
            return
        pose = np.stack([self._pose[v] for v in new])
        scan = torch.stack([self._scan[v] for v in new])
        points = np.concatenate([queries.src[:, :2], queries.rcv[:, :2]])
        seen = _seen_free(pose, scan.numpy(), points)  # (2K, V)
        tp = torch.as_tensor(pose, dtype=torch.float32)[None]
        src = torch.as_tensor(queries.src[:, :2], dtype=torch.float32)[None]
        rcv = torch.as_tensor(queries.rcv, dtype=torch.float32)[None]
        vis, free, cross = sight_parts(tp, scan[None], torch.ones(1, len(new), dtype=torch.bool),
                                       src, rcv, points=SIGHT_POINTS, max_depth=SIGHT_MAX_DEPTH)
        for j, v in enumerate(new):
            self._seen[(key, v)] = seen[:, j]
            self._parts[(key, v)] = (vis[0, ..., j], free[0, ..., j], cross[0, :, j])

    def warm(self, views: np.ndarray, key: Hashable, queries: Queries, target: np.ndarray,
             chunk: int = 256) -> None:
        """Do the per-view work of ``views`` for query set ``key`` now, ``chunk`` at a time."""
        self.base.warm(views, key, queries, target, chunk)
        ids = [int(v) for v in dict.fromkeys(np.asarray(views).tolist())]
        for s in range(0, len(ids), chunk):
            self._add_views(ids[s: s + chunk])
            self._query_parts(key, queries, ids[s: s + chunk])

    def errors(self, views: np.ndarray, key: Hashable, queries: Queries, target: np.ndarray
               ) -> np.ndarray:
        """(K,) float64 STFT L1 per query of the corrected prediction (as
        :meth:`~activerir.models.acoustic.ViewErrors.errors`)."""
        from activerir.models.sight import combine_sight

        ids = [int(v) for v in views]
        shape = (len(queries), *target.shape[1:])
        if self._log is None or self._log.shape != shape:
            self._log = torch.empty(shape)
        log_pred, gt = self.base.log_predict(np.asarray(ids), key, queries, target,
                                             out=self._log)
        self._add_views(ids)
        self._query_parts(key, queries, ids)
        grid = self.model.grid
        # (K, 2, F, T), in place of the log (numpy's exp is the faster here)
        base = np.exp(log_pred.numpy(), out=log_pred.numpy())
        parts = [self._parts[(key, v)] for v in ids]
        with torch.inference_mode():
            sight = combine_sight(*(torch.stack([p[i] for p in parts], dim=-1)[None]
                                    for i in range(3)))[0].numpy()
        poses = np.stack([self._pose[v] for v in ids])
        route = None
        if self.model.net.config.routes:
            from activerir.models.freespace import route_features

            scan = torch.stack([self._scan[v] for v in ids]).numpy()
            route = route_features(poses, scan, queries.src, queries.rcv,
                                   self.model.net.config.route_res)
        x = assemble_features(np.stack([self._echo[v] for v in ids]), poses,
                              np.stack([self._seen[(key, v)] for v in ids], axis=1),
                              sight, queries, grid.levels(base), route)
        with torch.inference_mode():
            xt = torch.from_numpy(x)
            g = self.model.net(xt)  # (K, 2, nf, nt)
            first = self.model.net.config.first_band
            if self._gain is None or self._gain.shape != base.shape:
                self._gain = torch.empty(base.shape)
            gain = grid.interpolate_torch(g, first, out=self._gain)  # (K, 2, F, T)
            early = self.model.net.early_gains(xt)
            gain[..., :early.shape[-1]] += early
            pred = np.exp(gain.numpy(), out=gain.numpy())
            pred *= base
            err = torch.from_numpy(pred).sub_(gt).abs_().flatten(1)
            # summed in float32, divided in float64: as the mean, at a fifth of its cost
            return (err.sum(-1).double() / err.shape[1]).numpy()
