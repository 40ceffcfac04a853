"""``make demo``: the main job end to end on the embedded tiny default.

Builds the tiny dataset (cached, hash-checked), draws a scene, renders one binaural RIR,
explores the scene with the committed policy and listens to the acoustic model it leaves (a
predicted RIR, the dry test signal auralized through it, an energy map beside the engine's),
and runs the agents and renderers that exist on it, writing everything under one folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def run_demo(out: str | Path, root: str | Path) -> dict[str, object]:
    from activerir.acoustics.render import render_rir_wav
    from activerir.data.build import BuildConfig, build_split, load_split
    from activerir.data.profiles import get_data_profile
    from activerir.io import write_json_atomic
    from activerir.scenes.resolve import resolve_scene
    from activerir.vision.show import show_scene

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for split in ("train", "val", "test"):
        build_split(BuildConfig(split=split, profile="tiny", root=str(root)))
    test = load_split("test", "tiny", root)
    scene_data = test[0]
    scene = resolve_scene(scene_data.scene_id, tiny=True)
    summary: dict[str, object] = {"scene": scene.name, "floor_area_m2": round(scene.floor_area, 1)}
    summary["scene_png"] = str(show_scene(scene, out / "scene.png"))
    nodes = scene_data.nodes
    far = np.argmax(np.linalg.norm(nodes - nodes[0], axis=1))
    src, rcv = nodes[0], nodes[far]
    summary["rir_wav"] = str(render_rir_wav(scene, tuple(src), (rcv[0], rcv[1], 90.0),
                                            out / "rir.wav",
                                            rays=get_data_profile("tiny").indirect_rays))
    summary["source"], summary["receiver"] = src.tolist(), [*rcv.tolist(), 90.0]
    summary["product"] = _product(root, out, src, rcv)
    summary["renderers"] = _renderers(test, out)
    summary["rollouts"] = _rollouts(test, out)
    write_json_atomic(out / "summary.json", summary)
    print(json.dumps(summary, indent=2))
    return summary


def _renderers(test: list, out: Path) -> dict[str, object]:
    """The committed FS-RIR (if this checkout has it) against the training-free baselines on
    the tiny test scene, over context sizes: a table in the summary and a plot."""
    from activerir.evaluation.renderer_eval import (
        EvalSettings,
        evaluate,
        model_factory,
        plot_reports,
    )
    from activerir.models.pretrained import default_weights

    specs = ["nearest", "mean"]
    weights = default_weights()
    if weights is not None:  # the committed renderer, and its FS-RIR alone
        specs[:0] = ["default", str(weights)]
    settings = EvalSettings(context_sizes=(1, 5, 20), contexts_per_scene=2)
    reports = []
    for spec in specs:
        name, factory = model_factory(spec, test[0].spec_profile)
        reports.append(evaluate(factory, test, settings, name=name, progress=False))
    table = {str(r["model"]): {str(row["context_size"]): round(row["stft_l1_mean"] * 1e3, 3)
                               for row in r["rows"]} for r in reports}
    return {"stft_l1_1e-3": table, "weights": str(weights) if weights else None,
            "noise_floor_1e-3": round(float(reports[0]["noise_floor_stft_l1"]) * 1e3, 3),
            "plot": str(plot_reports(reports, out / "renderers.png"))}


def _rollouts(test: list, out: Path) -> dict[str, object]:
    """One short episode of each baseline agent on the tiny test scene, scored by the committed
    FS-RIR when present (else the nearest-echo model): a JSON and a PNG per episode."""
    import torch

    from activerir.agents import BASELINES
    from activerir.agents.rollout import run_rollouts
    from activerir.env.config import EnvConfig
    from activerir.models.acoustic import acoustic_model_from_spec
    from activerir.models.pretrained import default_policy, default_weights

    spec = "default" if default_weights() is not None else "nearest"
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    model = acoustic_model_from_spec(spec, test[0].spec_profile)
    config = EnvConfig(time_budget=60, sample_budget=10)
    agents = list(BASELINES)
    policy = default_policy()
    if policy is not None:  # the committed ActiveRIR policy runs beside the baselines
        agents.append(str(policy))
    tables = {}
    for name in agents:
        tables[name] = run_rollouts(name, "test", 1, out / "rollouts", scenes=test,
                                    config=config, model=model, seed=0)
    print("\n\n".join(tables.values()))
    return {"acoustic_model": spec, "folder": str(out / "rollouts"), "agents": agents}


def _product(root: str | Path, out: Path, src: np.ndarray, rcv: np.ndarray) -> dict[str, object]:
    """The product path on the tiny test scene: the committed policy explores it (a context
    file and its picture), the committed FS-RIR predicts the RIR of the engine's pair above
    (``predicted_rir.wav``), the dry test signal is auralized through it (``dry.wav``,
    ``wet.wav``) and the predicted energy map, for a source amid the samples, is drawn beside
    the engine's (``map.png``)."""
    from activerir.acoustics.audio import dry_test_signal, write_wav
    from activerir.models.pretrained import default_policy, default_weights
    from activerir.product.acoustic_map import compute_map, plot_map
    from activerir.product.explore import ExploreConfig, explore, picture_path
    from activerir.product.room import RoomAcoustics

    policy = default_policy()
    if policy is None or default_weights() is None:
        return {"skipped": "this checkout has no committed policy or FS-RIR weights"}
    from activerir.data.build import load_split

    scene_id = load_split("test", "tiny", root)[0].scene_id
    cfg = ExploreConfig(scene=scene_id, agent=str(policy), profile="tiny", root=str(root),
                        time_budget=60, sample_budget=10, seed=0)
    explored, _ = explore(cfg, out / "room.acx")
    room = RoomAcoustics(explored)
    dry = write_wav(out / "dry.wav", dry_test_signal())
    wav = room.render_wav(src, (rcv[0], rcv[1], 90.0), out / "predicted_rir.wav", dry,
                          out / "wet.wav")
    # the map's source: the node nearest the samples' centre, where the context says most
    centre = explored.context.poses[:, :2].mean(axis=0)
    source = room.nodes[int(np.argmin(np.linalg.norm(room.nodes - centre, axis=1)))]
    amap = compute_map(room, source, "energy")
    return {"context": str(out / "room.acx"), "picture": str(picture_path(out / "room.acx")),
            "samples": len(explored.context), **wav,
            "map": str(plot_map(room, amap, out / "map.png")), "map_source": source.tolist(),
            "map_pearson_r": round(float(amap.pearson_r or float("nan")), 3),
            "map_max_abs_error_db": round(float(amap.summary().get("max_abs_error", np.nan)), 2)}
