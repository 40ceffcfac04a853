"""Product sub-commands: ``explore``, ``render``, ``acoustic-map``, ``test-signal`` and
``phase-bench``: from an exploration to an acoustic model one can query and listen to."""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from activerir.product.explore import ExploreConfig


@dataclass(frozen=True)
class ExploreArgs(ExploreConfig):
    """activerir explore"""

    out: str = "room.acx"  # the context file written (and its trajectory picture OUT.png)


@dataclass(frozen=True)
class RenderArgs:
    """activerir render"""

    context: str  # a context file from activerir explore
    source: tuple[float, ...] = ()  # X,Y of the source (m); X1,Y1,X2,Y2,... for several
    receiver: tuple[float, ...] = ()  # X,Y,THETA_DEG of the binaural receiver
    out: str = "rir.wav"  # predicted RIR (2 ch, left first, 16 kHz; OUT.K.wav per source)
    audio: tuple[str, ...] = ()  # dry WAV per source, mixed at the listener (resampled, mono)
    out_audio: str | None = None  # where the auralized WAV goes (needs --audio)
    renderer: str | None = None  # FS-RIR to use (default: the one the context was made for)


@dataclass(frozen=True)
class AcousticMapArgs:
    """activerir acoustic-map"""

    context: str  # a context file from activerir explore
    source: tuple[float, ...] = ()  # X,Y of the source (m)
    metric: str = "energy"  # energy, rt60, c50 or drr
    out: str = "map.png"  # the figure (a JSON with the values goes beside it)
    heading: float = 0.0  # receiver heading at every node (degrees)
    engine: bool = True  # also render the engine's map and the error map
    renders: int = 2  # engine renders averaged per node
    renderer: str | None = None  # FS-RIR to use (default: the one the context was made for)
    every_source: bool = False  # also score the map of every node as the source (needs engine)


@dataclass(frozen=True)
class TestSignalArgs:
    """activerir test-signal"""

    out: str = "dry.wav"  # the dry test signal (mono, 16 kHz float WAV)
    seconds: float = 2.0  # its length


@dataclass(frozen=True)
class PhaseBenchArgs:
    """activerir phase-bench"""

    context: str  # a context file explored in a scene of a built dataset
    root: str = "data"  # dataset root holding the scene's ground truth
    iters: str = "0,10,30,100"  # Griffin-Lim iterations to measure, comma-separated


@contextlib.contextmanager
def _errors(command: str) -> Iterator[None]:
    """Bad input ends the command with its message and exit status 1 (as every command), a
    stale or corrupt context file included."""
    from activerir.cliargs import user_errors
    from activerir.io import StaleFileError

    with user_errors(command):
        try:
            yield
        except StaleFileError as exc:
            raise ValueError(str(exc)) from exc


def cmd_explore(a: ExploreArgs) -> int:
    from dataclasses import asdict

    from activerir.product.explore import explore, picture_path

    cfg = ExploreConfig(**{k: v for k, v in asdict(a).items() if k != "out"})
    with _errors("explore"):
        result, record = explore(cfg, a.out, log=lambda m: print(m, file=sys.stderr))
    m = result.meta
    print(json.dumps({"context": a.out, "picture": str(picture_path(a.out)),
                      "scene": m["scene"]["name"], "source": m["scene"]["source"],
                      "agent": m["agent"], "samples": len(result.context),
                      "explored_m2": round(m["explored_area"], 1),
                      "eval_stft_l1_1e-3": None if m["eval_stft_l1"] is None
                      else round(m["eval_stft_l1"] * 1e3, 3)}))
    return 0


def cmd_render(a: RenderArgs) -> int:
    from activerir.product.room import load_context

    if not a.source or len(a.source) % 2 or len(a.receiver) != 3:
        raise SystemExit(f"activerir render: error: need --source X,Y (or X1,Y1,X2,Y2,... for "
                         f"several) and --receiver X,Y,THETA_DEG, got --source {a.source} "
                         f"--receiver {a.receiver}")
    sources = a.source if len(a.source) == 2 else [a.source[i:i + 2]
                                                   for i in range(0, len(a.source), 2)]
    with _errors("render"):
        room = load_context(a.context, a.renderer)
        summary = room.render_wav(sources, a.receiver, a.out, a.audio or None, a.out_audio)
    print(json.dumps(summary))
    return 0


def cmd_acoustic_map(a: AcousticMapArgs) -> int:
    from activerir.io import write_json_atomic
    from activerir.product.acoustic_map import check_metric, compute_map, every_source_r, plot_map
    from activerir.product.room import load_context

    if len(a.source) != 2:
        raise SystemExit(f"activerir acoustic-map: error: need --source X,Y, got {a.source}")
    if a.every_source and not a.engine:
        raise SystemExit("activerir acoustic-map: error: --every-source compares with the "
                         "engine's maps; it cannot go with --no-engine")
    with _errors("acoustic-map"):
        check_metric(a.metric)
        room = load_context(a.context, a.renderer)
        amap = compute_map(room, a.source, a.metric, a.heading, a.engine, a.renders)
        path = plot_map(room, amap, a.out)
        every = (every_source_r(room, a.metric, a.heading, a.renders) if a.every_source
                 else None)
    summary = amap.summary() | {"figure": str(path)}
    if every is not None:
        summary["every_source"] = every
    write_json_atomic(Path(a.out).with_suffix(".json"), summary | {
        "node_xy": amap.nodes, "predicted": amap.predicted, "engine": amap.engine})
    print(json.dumps(summary))
    return 0


def cmd_test_signal(a: TestSignalArgs) -> int:
    from activerir.acoustics.audio import dry_test_signal, write_wav

    with _errors("test-signal"):
        if not 1.5 <= a.seconds <= 600.0:
            raise ValueError(f"--seconds {a.seconds}: the test signal takes 1.5 to 600 s")
        path = write_wav(a.out, dry_test_signal(seconds=a.seconds))
    print(f"wrote {path}")
    return 0


def cmd_phase_bench(a: PhaseBenchArgs) -> int:
    from activerir.product.phase_bench import phase_bench

    with _errors("phase-bench"):
        iters = tuple(int(s) for s in a.iters.split(",") if s)
        result = phase_bench(a.context, a.root, iters)
    print(json.dumps(result))
    return 0


COMMANDS = {
    "explore": (ExploreArgs, cmd_explore,
                "explore a scene with an agent; save the context as a .acx file", ()),
    "render": (RenderArgs, cmd_render,
               "predict a binaural RIR from a context file as a WAV (optionally auralize)", ()),
    "acoustic-map": (AcousticMapArgs, cmd_acoustic_map,
                     "map a predicted acoustic parameter over the scene for one source", ()),
    "test-signal": (TestSignalArgs, cmd_test_signal,
                    "write the project's dry test signal (clicks, sweep, tone)", ()),
    "phase-bench": (PhaseBenchArgs, cmd_phase_bench,
                    "Griffin-Lim: waveform vs predicted magnitude error, torch vs library", ()),
}
