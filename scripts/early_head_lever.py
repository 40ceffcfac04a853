"""Refit the default corrector's early head over more frames: a lever on frames 4-8.

The committed corrector (level-cpu v5) gives the first 4 frames (31 ms) a gain per frequency
bin on top of its cells' gains; frames 4-8 (31-62 ms, the first reflections' tail) get the
cells' gains only, and that band is the one furthest from the issue's target (0.675 of one
engine render at 20 samples against 0.6). This script keeps v5's cells (fitted on 280 scenes)
as they are and fits a new early head of each ``--frames`` count on the first
``--num-scenes`` training scenes' low-noise examples, with v5's own example settings (16
contexts a scene, routes on a 0.4 m grid, seed 0: the contexts v5 was fitted on). A head of
4 frames refitted the same way is the control: it tells the scenes' part from the frames'.

Each corrector is written as ``OUT_DIR/level-early<E>.pt`` (loadable as any renderer, e.g.
``activerir eval-renderer --model OUT_DIR/level-early8.pt --compare default``), with its
fit's early L1 on the validation split's low-noise examples, printed as one JSON line last.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    from activerir.data.build import iter_split
    from activerir.models.acoustic import acoustic_model_from_spec, renderer_digest
    from activerir.models.level import LevelNet, default_level
    from activerir.training.level import FitLevelArgs, cached_scene_examples, with_cell_gains
    from activerir.training.level_fit import fit_early_head

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="4,8", help="early-head frame counts to fit, a,b,...")
    ap.add_argument("--num-scenes", type=int, default=56, help="first N training scenes")
    ap.add_argument("--val-scenes", type=int, default=None, help="first N validation scenes")
    ap.add_argument("--examples-cache", default="runs/level/examples-early",
                    help="keeps each scene's examples for the next run")
    ap.add_argument("--out-dir", default="runs/level/early")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--split", action="store_true",
                    help="also fit each longer head as a second head over the frames after "
                         "the committed one's, which is kept as it is")
    ap.add_argument("--warm", action="store_true",
                    help="also fit each longer head from the committed one (its frames "
                         "copied, the others starting at no gain)")
    a = ap.parse_args()
    frames = sorted({int(f) for f in a.frames.split(",") if f})
    if not frames or frames[0] < 1:
        raise SystemExit(f"--frames {a.frames!r}: expected positive frame counts like 4,8")
    torch.set_num_threads(a.threads)
    level_path = default_level()
    if level_path is None:
        raise SystemExit("no committed level corrector to start from")
    v5, meta = LevelNet.load(level_path)
    cfg = v5.config
    fit = FitLevelArgs(model=str(meta.get("base", "fsrir")), num_scenes=a.num_scenes,
                       val_scenes=a.val_scenes, contexts_per_scene=16, route_res=cfg.route_res,
                       routes=cfg.routes, first_band=cfg.first_band, max_gain=cfg.max_gain,
                       early_frames=max(frames), examples_cache=a.examples_cache,
                       progress=False)
    t0 = time.perf_counter()
    base, digest = None, renderer_digest(fit.model) or fit.model

    def clean_parts(split: str, n: int | None, stream0: int) -> tuple[np.ndarray, ...]:
        nonlocal base
        xs, pes, ges = [], [], []
        for si, d in enumerate(iter_split(split, "cpu", "data", n)):
            if base is None:
                base = acoustic_model_from_spec(fit.model, d.spec_profile)
            ex, _ = cached_scene_examples(d, stream0 + si, base, v5.grid, fit, digest)
            x, clean, pe, ge = ex[0], ex[4].astype(bool), ex[5], ex[6]
            xs.append(x[clean])
            pes.append(pe)
            ges.append(ge)
            print(f"[early-head] {split} {si + 1}: {d.scene_id} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        return tuple(np.concatenate(v) for v in (xs, pes, ges))

    x, pe, ge = clean_parts("train", a.num_scenes, 0)
    vx, vpe, vge = clean_parts("val", a.val_scenes, 1000)  # fit-level's validation streams
    out_dir = Path(a.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scores: dict[str, object] = {"train_examples": len(x), "val_examples": len(vx)}
    gt = torch.as_tensor(vge)

    def score(net: LevelNet) -> dict[str, float]:
        """The validation examples' L1 in frames 0-4 and 4-8, the cells' gains alone and with
        the early head."""
        e = net.config.early_frames
        with torch.no_grad():
            vc = torch.as_tensor(with_cell_gains(net, vx, vpe))  # every frame of the examples
            full = vc.clone()
            full[..., :e] *= net.early_gains(torch.as_tensor(vx)).exp()
        return {f"val_l1_frames_{lo}_{hi}_{k}": float((v[..., lo:hi] - gt[..., lo:hi]).abs().mean())
                for lo, hi in ((0, 4), (4, 8), (8, 16)) if hi <= gt.shape[-1]
                for k, v in (("cells", vc), ("corrected", full))}

    scores["committed"] = score(v5)
    print(f"[early-head] {level_path.name}: {json.dumps(scores['committed'])}", flush=True)
    longer = [m for m, on in (("warm", a.warm), ("split", a.split)) if on]
    for e in frames:
        for mode in ["cold"] + (longer if e > cfg.early_frames else []):
            split = cfg.early_frames if mode == "split" else 0
            net = LevelNet(v5.in_dim, v5.grid, replace(cfg, early_frames=e, early_split=split))
            # the cells (and for a split head its first head, v5's own) from v5
            keep = {k: v for k, v in v5.state_dict().items()
                    if split or not k.startswith("early.")}
            missing = net.load_state_dict(keep, strict=False).missing_keys
            if any(not k.startswith("early") for k in missing):
                raise SystemExit(f"cells of {level_path} do not fit: {missing}")
            if mode == "warm":
                warm_start(net, v5)
            fit_early_head(net, x, with_cell_gains(net, x, pe[..., :e]), ge[..., :e],
                           late_only=mode == "split")
            net.round_weights()
            row = score(net)
            name = f"early{e}" + ("" if mode == "cold" else f"-{mode}")
            path = net.save(out_dir / f"level-{name}.pt", {
                **meta, "early_head": {"frames": e, "scenes": a.num_scenes, "mode": mode,
                                       "from": str(level_path.name), **row}})
            scores[name] = {"path": str(path), **row}
            print(f"[early-head] {name}: {json.dumps(row)}", flush=True)
    scores["seconds"] = time.perf_counter() - t0
    print(json.dumps(scores))


def warm_start(net, old) -> None:
    """``net``'s early head from ``old``'s: the hidden layers copied, the output rows of the
    frames ``old`` has copied and the others zero (no gain), so the fit starts from ``old``."""
    e_old, e_new = old.config.early_frames, net.config.early_frames
    with torch.no_grad():
        for i in (0, 2):
            net.early[i].load_state_dict(old.early[i].state_dict())
        w = net.early[4].weight.view(2, -1, e_new, net.early[4].weight.shape[1])
        b = net.early[4].bias.view(2, -1, e_new)
        w.zero_()
        b.zero_()
        w[:, :, :e_old] = old.early[4].weight.view(2, -1, e_old, w.shape[-1])
        b[:, :, :e_old] = old.early[4].bias.view(2, -1, e_old)


if __name__ == "__main__":
    main()
