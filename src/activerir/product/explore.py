"""``activerir explore``: one episode of an agent in a scene, saved as an ``.acx`` context.

The scene is a name or a mesh file. A scene of a built dataset (``<root>/<profile>/<split>/``)
is read from there; any other (an unbuilt name, a saved ``.npz`` scene, an imported mesh) gets
what an episode needs built on the spot: its navigation graph, the RGB-D view and the echo at
every (node, heading) (seconds for a small flat). Such a scene has no evaluation ground truth,
so its context records no evaluation error. The agent's reward is switched off: an episode
here only collects samples, and no renderer is called until the context is queried.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.data.scene_data import SceneData
from activerir.env.config import EnvConfig
from activerir.product.context_file import ExploredContext, RendererInfo
from activerir.scenes.scene import Scene


@dataclass(frozen=True)
class ExploreConfig:
    """One exploration."""

    scene: str  # a scene name (e.g. tiny-test-000-apartment), a saved scene .npz, or a mesh
    agent: str = "uniform"  # a baseline (uniform, frontier, random, ...) or a policy .pt
    profile: str = "tiny"  # dataset profile the scene belongs to (engine rays, image size)
    root: str = "data"  # dataset root searched for the scene's built entry
    time_budget: int = EnvConfig.time_budget  # T, steps of the episode
    sample_budget: int = EnvConfig.sample_budget  # N, echo samples of the episode
    seed: int = 0  # seeds the start pose and the agent
    renderer: str = "default"  # the FS-RIR the context is for: default or a .pt
    label_map: str | None = None  # JSON file, mesh category substring -> "label.material"
    format: str | None = None  # scan format: scannet, mp3d, hm3d or replica (default: detected)
    up: str | None = None  # the mesh's up axis, y or z (default: detected for a scan)
    close: bool = False  # close an open scan: ceiling at the wall tops, walls raised, holes capped
    close_height: float | None = None  # the ceiling height --close puts (default: the wall tops)

    def scan_import(self) -> dict[str, Any]:
        """How the scene file is imported, as the context records it (absolute paths)."""
        out: dict[str, Any] = {"format": self.format, "up": self.up, "close": self.close,
                               "close_height": self.close_height}
        if self.label_map is not None:
            out["label_map"] = str(Path(self.label_map).resolve())
        return {k: v for k, v in out.items() if v not in (None, False)}


def resolve_imported(ref: str, tiny: bool, how: dict[str, Any]) -> Scene:
    """The scene ``ref`` imported as ``how`` says (:meth:`ExploreConfig.scan_import`)."""
    from activerir.scenes.resolve import resolve_scene
    from activerir.scenes.scans.importer import ScanOptions

    opts = {k: v for k, v in how.items() if k != "label_map"}
    return resolve_scene(ref, tiny=tiny, label_map=how.get("label_map"),
                         scan=ScanOptions(**opts))


def scene_source(ref: str) -> tuple[str, Path | None]:
    """How a scene reference is stored: a path made absolute (a file), else the name."""
    p = Path(ref)
    if p.suffix.lower() in (".npz", ".json", ".obj", ".ply", ".glb", ".gltf"):
        if not p.exists():
            raise FileNotFoundError(f"scene file {ref}: no such file")
        return str(p.resolve()), p
    return ref, None


def find_built(name: str, profile: str, root: str | Path) -> SceneData | None:
    """The built dataset entry of scene ``name`` under ``root`` (None if not built or stale)."""
    from activerir.data.build import scene_config, split_dir
    from activerir.data.profiles import get_data_profile
    from activerir.io import StaleFileError, config_hash
    from activerir.scenes.splits import split_specs

    prof = get_data_profile(profile)
    for split in ("train", "val", "test"):
        for spec in split_specs(split, tiny=prof.tiny_scenes):
            if spec.name != name:
                continue
            path = split_dir(root, prof.name, split) / f"{name}.npz"
            if not path.exists():
                return None
            try:
                return SceneData.load(path, cfg_hash=config_hash(scene_config(spec, prof)))
            except StaleFileError:
                return None
    return None


def build_on_the_spot(scene: Scene, profile: str) -> SceneData:
    """What an episode in ``scene`` needs, rendered now with the dataset profile's engine and
    camera settings. Its evaluation fields hold one placeholder query (the reward is off)."""
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig
    from activerir.acoustics.spectrogram import get_profile, stft_mag
    from activerir.data.profiles import get_data_profile
    from activerir.scenes.navgrid import NavConfig, navgrid_report, scene_navgrid
    from activerir.scenes.scans.openness import check_closed
    from activerir.vision.camera import CameraConfig, RGBDCamera

    check_closed(scene)  # an open scan has no navigable floor either: say why first
    prof = get_data_profile(profile)
    spec = get_profile(prof.spec_profile)
    grid = scene_navgrid(scene, NavConfig(spacing=prof.nav_spacing))  # fitted for a user's mesh
    if grid.num_nodes < 2:
        raise ValueError(f"scene {scene.name} has {grid.num_nodes} navigable node(s); an "
                         "exploration needs a floor of at least two 1 m cells")
    n = grid.num_nodes
    poses = np.column_stack([np.repeat(grid.nodes, 4, axis=0),
                             np.tile(np.arange(4) * np.pi / 2, n)])
    cam_cfg = CameraConfig(size=prof.image_size)
    rgb, depth = RGBDCamera(scene, cam_cfg).render_batch(poses)
    s = prof.image_size
    sim = AcousticSimulator(scene, EngineConfig(indirect_rays=prof.indirect_rays,
                                                length=spec.raw_length))
    echo = sim.echoes(poses).reshape(n, 4, 2, -1)
    q_src, q_rcv = grid.nodes[:1].astype(np.float64), np.array([[*grid.nodes[-1], 0.0]])
    wave = sim.render(q_src, q_rcv)
    mag = stft_mag(wave, spec).numpy().astype(np.float16)
    f16 = np.float16
    meta = {"scene_id": scene.name, "dataset_profile": prof.name,
            "spec_profile": prof.spec_profile, "scene_digest": scene.digest(),
            "num_nodes": n, "clean_renders": 2, "built_on_the_spot": True,
            "navgrid": navgrid_report(grid), "config": {"camera": asdict(cam_cfg)}}
    return SceneData(scene_id=scene.name, dataset_profile=prof.name,
                     spec_profile=prof.spec_profile, nodes=grid.nodes, neighbors=grid.neighbors,
                     geodesic=grid.geodesic.astype(np.float32), rgb=rgb.reshape(n, 4, s, s, 3),
                     depth=depth.reshape(n, 4, s, s).astype(f16), echo=echo.astype(f16),
                     eval_src=q_src, eval_rcv=q_rcv, eval_wave=wave.astype(f16),
                     pool_src=q_src, pool_rcv=q_rcv, pool_wave=wave.astype(f16),
                     noise_wave=wave.astype(f16), eval_mag_a=mag, eval_mag_b=mag, meta=meta)


def explore(cfg: ExploreConfig, out: str | Path, picture: bool = True,
            log: Any = None) -> tuple[ExploredContext, dict[str, Any]]:
    """Run one episode of ``cfg.agent`` and save its context to ``out`` (and the trajectory
    picture beside it, ``<out>.png``); returns the context and the episode's record."""
    from activerir.agents import expand_agents
    from activerir.agents.rollout import agent_label, run_episode, save_picture
    from activerir.data.profiles import get_data_profile
    from activerir.env.config import EnvConfig, RewardConfig
    from activerir.env.environment import ActiveAcousticSamplingEnv
    from activerir.models.acoustic import load_renderer, scene_bounds

    say = log or (lambda _msg: None)
    agent = expand_agents(cfg.agent)
    if len(agent) != 1:
        raise ValueError(f"--agent {cfg.agent!r}: explore runs one agent, got {agent}")
    ref, _ = scene_source(cfg.scene)
    how = cfg.scan_import()
    scene = resolve_imported(ref, get_data_profile(cfg.profile).tiny_scenes, how)
    data = None if Path(cfg.scene).suffix else find_built(cfg.scene, cfg.profile, cfg.root)
    if data is not None and data.meta.get("scene_digest") != scene.digest():
        data = None  # the dataset was built from another version of the scene
    source = "dataset" if data is not None else "built on the spot"
    if data is None:
        say(f"scene {scene.name}: not in a built {cfg.profile!r} dataset under {cfg.root}; "
            "rendering its views and echoes now")
        data = build_on_the_spot(scene, cfg.profile)
    info = RendererInfo.resolve(cfg.renderer, data.spec_profile)
    model = load_renderer(info.path, spec_profile=data.spec_profile, bounds=scene_bounds(data))
    env_cfg = EnvConfig(time_budget=cfg.time_budget, sample_budget=cfg.sample_budget,
                        reward=RewardConfig(acoustic=0.0, final=0.0))
    env = ActiveAcousticSamplingEnv(scenes=[data], config=env_cfg, acoustic_model=model)
    has_truth = source == "dataset"
    if has_truth:
        record = run_episode(env, agent[0], cfg.seed, model)
    else:  # no ground truth to score against: score with the nearest-echo model, then drop it
        from activerir.env.models import NearestEchoModel

        record = run_episode(env, agent[0], cfg.seed, NearestEchoModel(data.spec_profile))
        record["final_error"] = float("nan")
    if env.core.taken[0] == 0:
        raise ValueError(f"agent {cfg.agent!r} took no sample in {cfg.time_budget} steps; "
                         "raise --time-budget or use another agent")
    meta = {
        "scene": {"ref": ref, "name": scene.name, "digest": scene.digest(), "source": source}
        | ({"import": how} if how else {}),  # how a scan was imported, to import it again
        "dataset_profile": data.dataset_profile, "spec_profile": data.spec_profile,
        "renderer": asdict(info), "agent": agent_label(agent[0]), "agent_spec": agent[0],
        "seed": cfg.seed, "time_budget": cfg.time_budget, "sample_budget": cfg.sample_budget,
        "explored_area": record["explored_area"],
        "eval_stft_l1": record["final_error"] if has_truth else None,
        "bounds": [float(v) for v in scene.bounds[:, :2].ravel()],
    }
    result = ExploredContext(env.core.context_of(0), np.asarray(record["trajectory"]),
                             np.asarray(data.nodes, np.float64), meta)
    result.save(out)
    if picture:
        save_picture(env, record, picture_path(out))
    return result, record


def picture_path(out: str | Path) -> Path:
    """The trajectory picture written beside a context file: ``room.acx`` -> ``room.png``."""
    return Path(out).with_suffix(".png")
