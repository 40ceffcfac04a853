"""The ``activerir`` command: one sub-command per entry point, each with a typed config.

Every run logs its resolved config (as JSON) so that it can be replayed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from activerir.cliargs import add_dataclass_args, from_args
from activerir.cliargs import user_errors as _user_errors
from activerir.data.profiles import BuildConfig
from activerir.io import to_jsonable

if TYPE_CHECKING:
    from activerir.scenes.scans.importer import ScanOptions

#: build-data's --shard default: BuildConfig's (rank, world) as RANK/WORLD
_SHARD = "/".join(map(str, BuildConfig.shard))


@dataclass(frozen=True)
class BuildDataArgs:
    """activerir build-data"""

    split: str = BuildConfig.split  # train, val or test
    profile: str = BuildConfig.profile  # dataset profile: tiny, cpu or paper
    root: str = BuildConfig.root  # dataset root folder
    num_scenes: int | None = BuildConfig.num_scenes  # build only the first N scenes of the split
    workers: int = BuildConfig.workers  # scenes built in parallel (processes)
    shard: str = _SHARD  # RANK/WORLD: build every WORLD-th scene starting at RANK
    threads: int = BuildConfig.threads  # engine threads per worker (0: cores / workers)


@dataclass(frozen=True)
class ShowSceneArgs:
    """activerir show-scene"""

    scene: str  # a scene name (e.g. train-0003), a saved scene .npz, or a mesh file
    out: str = "scene.png"  # output PNG
    profile: str = "cpu"  # dataset profile whose scenes are meant (tiny names differ)
    views: int = 4  # sample RGB-D views to show
    label_map: str | None = None  # JSON file, mesh category substring -> "label.material"
    format: str | None = None  # scan format: scannet, mp3d, hm3d or replica (default: detected)
    up: str | None = None  # the mesh's up axis, y or z (default: detected for a scan)
    close: bool = False  # close an open scan: ceiling at the wall tops, walls raised, holes capped
    close_height: float | None = None  # the ceiling height --close puts (default: the wall tops)


@dataclass(frozen=True)
class RirArgs:
    """activerir rir"""

    scene: str  # a scene name, a saved scene .npz, or a mesh file
    source: tuple[float, ...] = ()  # X,Y of the omnidirectional source (m)
    receiver: tuple[float, ...] = ()  # X,Y,THETA_DEG of the binaural receiver
    out: str = "rir.wav"  # output WAV (2 channels, left first, 16 kHz)
    profile: str = "cpu"  # dataset profile: sets engine rays and RIR length
    rays: int | None = None  # indirect rays (default: the profile's)
    seconds: float = 1.0  # RIR length written
    label_map: str | None = None  # JSON file, mesh category substring -> "label.material"
    format: str | None = None  # scan format: scannet, mp3d, hm3d or replica (default: detected)
    up: str | None = None  # the mesh's up axis, y or z (default: detected for a scan)
    close: bool = False  # close an open scan: ceiling at the wall tops, walls raised, holes capped
    close_height: float | None = None  # the ceiling height --close puts (default: the wall tops)


@dataclass(frozen=True)
class DemoArgs:
    """activerir demo"""

    out: str = "demo_out"  # output folder
    root: str = ".cache/data"  # dataset root for the tiny dataset


def _print_config(name: str, cfg: object) -> None:
    print(f"[activerir {name}] config: {json.dumps(to_jsonable(cfg), sort_keys=True)}",
          file=sys.stderr)


def cmd_build_data(a: BuildDataArgs) -> int:
    from activerir.data.build import build_split

    try:
        rank, world = (int(x) for x in a.shard.split("/"))
    except ValueError:
        raise SystemExit(f"--shard must be RANK/WORLD like 0/4, got {a.shard!r}") from None
    cfg = BuildConfig(split=a.split, profile=a.profile, root=a.root, num_scenes=a.num_scenes,
                      workers=a.workers, shard=(rank, world), threads=a.threads)
    paths = build_split(cfg)
    size = sum(p.stat().st_size for p in paths if p.exists())
    print(json.dumps({"split": a.split, "profile": a.profile, "scenes": len(paths),
                      "bytes": size}))
    return 0


def scan_options(a: ShowSceneArgs | RirArgs) -> ScanOptions:
    """The scan import options of a command's arguments."""
    from activerir.scenes.scans.importer import ScanOptions

    return ScanOptions(format=a.format, up=a.up, close=a.close, close_height=a.close_height)


def cmd_show_scene(a: ShowSceneArgs) -> int:
    from activerir.data.profiles import get_data_profile
    from activerir.scenes.resolve import resolve_scene
    from activerir.scenes.scans.openness import open_message
    from activerir.vision.show import show_scene

    with _user_errors("show-scene"):
        tiny = get_data_profile(a.profile).tiny_scenes
        scene = resolve_scene(a.scene, tiny=tiny, label_map=a.label_map, scan=scan_options(a))
        op = scene.meta.get("openness")
        shown = scene
        if op is not None and not op["closed"]:
            # an open scan has no floor with something above it, so no navigation graph:
            # draw it as --close would close it, and say so
            print(f"activerir show-scene: warning: {open_message(scene, op)}; drawn as "
                  "--close would close it", file=sys.stderr)
            from activerir.scenes.scans.openness import close_scene

            shown = close_scene(scene, a.close_height)
        path = show_scene(shown, a.out, views=a.views)
    print(f"wrote {path}")
    if op is not None:  # what an imported scan is missing, and whether it can be rendered
        print(json.dumps({"openness": op, "closed_by": scene.meta.get("closed_by")}))
    return 0


def cmd_rir(a: RirArgs) -> int:
    from activerir.acoustics.render import render_rir_wav
    from activerir.data.profiles import get_data_profile
    from activerir.scenes.resolve import resolve_scene

    if len(a.source) != 2 or len(a.receiver) != 3:
        raise SystemExit(f"activerir rir: error: need --source X,Y and --receiver X,Y,THETA_DEG, "
                         f"got --source {a.source} --receiver {a.receiver}")
    with _user_errors("rir"):
        prof = get_data_profile(a.profile)
        scene = resolve_scene(a.scene, tiny=prof.tiny_scenes, label_map=a.label_map,
                              scan=scan_options(a))
        path = render_rir_wav(scene, a.source, a.receiver, a.out,
                              rays=a.rays or prof.indirect_rays, seconds=a.seconds)
    print(f"wrote {path}")
    return 0


def cmd_demo(a: DemoArgs) -> int:
    from activerir.demo import run_demo

    run_demo(a.out, a.root)
    return 0


COMMANDS: dict[str, tuple[type, Callable[..., int], str, tuple[str, ...]]] = {
    "build-data": (BuildDataArgs, cmd_build_data, "build the per-scene dataset", ()),
    "show-scene": (ShowSceneArgs, cmd_show_scene, "draw a scene and sample views", ("scene",)),
    "rir": (RirArgs, cmd_rir, "render one binaural RIR to a WAV file", ()),
    "demo": (DemoArgs, cmd_demo, "the main job on the embedded tiny default", ()),
}


def _register_extra() -> None:
    """Sub-commands of the later pipeline stages. Imported here, not at the top, so that the
    light commands start fast; a broken import fails loudly instead of hiding its commands."""
    import importlib

    for mod in ("activerir.bench", "activerir.agents.cli", "activerir.training.cli",
                "activerir.evaluation.cli", "activerir.product.cli"):
        COMMANDS.update(importlib.import_module(mod).COMMANDS)


_NEGATIVE_VALUE = re.compile(r"-\.?\d[\d.,eE+-]*")


def join_negative_values(argv: list[str]) -> list[str]:
    """``--source -0.05,2.5`` as ``--source=-0.05,2.5``: argparse takes a value that starts with
    '-' and is not a plain number for an option and fails with "expected one argument"."""
    out: list[str] = []
    for tok in argv:
        prev = out[-1] if out else ""
        if _NEGATIVE_VALUE.fullmatch(tok) and prev.startswith("--") and "=" not in prev:
            out[-1] = f"{prev}={tok}"
        else:
            out.append(tok)
    return out


def main(argv: list[str] | None = None) -> int:
    _register_extra()
    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    parser = argparse.ArgumentParser(prog="activerir", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (cls, _fn, help_text, positional) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        add_dataclass_args(p, cls, positional)
    ns = parser.parse_args(argv)
    cls, fn, _, _ = COMMANDS[ns.command]
    with _user_errors(ns.command):
        cfg = from_args(cls, ns)  # a config's own checks (__post_init__) name bad values
    _print_config(ns.command, cfg)
    if os.environ.get("ACTIVERIR_TRACEBACK"):
        return fn(cfg)
    # Bad input found deep inside a command (a missing checkpoint, a negative budget) ends
    # with its message and exit status 1, not a traceback; ACTIVERIR_TRACEBACK=1 shows it.
    with _user_errors(ns.command):
        return fn(cfg)


if __name__ == "__main__":
    sys.exit(main())
