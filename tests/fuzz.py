"""Fuzzing for issue 12: random poses never crash the engine, bad CLI arguments never end in
a traceback. Run by tests/test_fuzz.py in a subprocess (a segfault then fails the test instead
of killing pytest), or by hand for longer:

    nice -n 19 env OMP_NUM_THREADS=1 .venv/bin/python tests/fuzz.py engine --seconds 600
    nice -n 19 env OMP_NUM_THREADS=1 .venv/bin/python tests/fuzz.py cli --seconds 600

A run stops at ``--cases`` cases or after ``--seconds``, whichever comes first; at a fixed seed
a case count makes the same cases on every machine (CI's bound), a time does not.

Each case is printed (flushed) before it runs, so the last line names a case that crashed the
process; the last line of a finished run is a JSON summary with the counts tried and passed.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import signal
import sys
import tempfile
import time
import traceback
import typing
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _say(line: str) -> None:
    print(line, flush=True)


# ---------------------------------------------------------------------------- engine
def _engine_scenes(rng: np.random.Generator, folder: Path) -> list:
    from flat_mesh import FLAT_LABEL_MAP, build_flat_glb

    from activerir.scenes.generator import generate_scene
    from activerir.scenes.scene import Scene, shoebox

    scenes = [Scene.from_mesh(build_flat_glb(folder / "flat.glb"), FLAT_LABEL_MAP),
              shoebox((4.0, 3.0, 2.5))]
    for kind in ("apartment", "house", "office"):
        seed = int(rng.integers(0, 100_000))
        scenes.append(generate_scene(seed, kind=kind))
    return scenes


def _random_points(rng: np.random.Generator, scene, nodes: np.ndarray, n: int) -> np.ndarray:
    """Poses (n, 3): anywhere in the bounds (inside furniture and walls too), on navigation
    nodes, a few cm off them, on the bounds, and a few non-finite ones."""
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    out = np.empty((n, 3))
    for i in range(n):
        kind = rng.choice(6, p=[0.2, 0.4, 0.2, 0.08, 0.08, 0.04])
        if kind == 0 or not len(nodes):
            xy = rng.uniform(lo, hi)
        elif kind == 1:
            xy = nodes[rng.integers(len(nodes))]
        elif kind == 2:
            xy = nodes[rng.integers(len(nodes))] + rng.normal(0, 0.3, 2)
        elif kind == 3:
            xy = np.where(rng.random(2) < 0.5, lo, hi) + rng.normal(0, 0.01, 2)
        elif kind == 4:
            xy = rng.uniform(lo - 1, hi + 1)
        else:
            xy = rng.choice([np.nan, np.inf, -np.inf, 1e12], 2)
        theta = rng.choice([0.0, rng.uniform(-10, 10), 1e6, np.pi / 2])
        out[i] = (*xy, theta)
    return out


def fuzz_engine(seconds: float, seed: int, cases: float = float("inf")) -> dict[str, object]:
    from activerir.acoustics.engine import AcousticSimulator, EngineConfig, EngineError
    from activerir.scenes.navgrid import build_navgrid

    rng = np.random.default_rng(seed)
    counts = {"tried": 0, "rendered": 0, "refused": 0, "engine_error": 0, "failed": 0}
    failures: list[str] = []
    engine_errors: list[str] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = _engine_scenes(rng, Path(tmp))
        nodes = []
        for s in scenes:
            try:
                nodes.append(build_navgrid(s).nodes)
            except ValueError:
                nodes.append(np.zeros((0, 2)))
        while time.perf_counter() - t0 < seconds and counts["tried"] < cases:
            k = int(rng.integers(len(scenes)))
            scene = scenes[k]
            config = EngineConfig(indirect_rays=int(rng.integers(20, 200)),
                                  length=int(rng.integers(200, 3000)),
                                  threads=int(rng.integers(0, 3)),
                                  direct_rays=int(rng.integers(10, 500)),
                                  source_rays=int(rng.integers(10, 200)))
            with AcousticSimulator(scene, config) as sim:
                for _ in range(int(rng.integers(1, 6))):
                    if counts["tried"] >= cases:
                        break
                    n = int(rng.integers(1, 5))
                    a = _random_points(rng, scene, nodes[k], n)
                    b = _random_points(rng, scene, nodes[k], n)
                    echo = rng.random() < 0.3
                    case = (f"case {counts['tried']}: {scene.name} {'echoes' if echo else 'render'}"
                            f" threads={config.threads} rays={config.indirect_rays} "
                            f"a={np.round(a, 3).tolist()} b={np.round(b, 3).tolist()}")
                    _say(case)
                    counts["tried"] += 1
                    try:
                        with _quiet():
                            out = sim.echoes(a) if echo else sim.render(a[:, :2], b)
                        assert out.shape == (n, 2, config.length) and np.isfinite(out).all()
                        counts["rendered"] += 1
                    except ValueError:
                        counts["refused"] += 1
                    except EngineError as exc:
                        counts["engine_error"] += 1
                        engine_errors.append(str(exc)[:200])
                    except Exception:  # noqa: BLE001 - any other exception is what we look for
                        counts["failed"] += 1
                        failures.append(case + "\n" + traceback.format_exc())
    counts["passed"] = counts["tried"] - counts["failed"]
    return {"mode": "engine", **counts, "seconds": round(time.perf_counter() - t0, 1),
            "failures": failures[:5], "engine_errors": engine_errors[:3]}


@contextlib.contextmanager
def _quiet():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


# ---------------------------------------------------------------------------- CLI
#: (command, field) pairs not fuzzed: bugs found by this fuzzer in code owned elsewhere,
#: reported and left to their owners (printed with every CLI run so they are not forgotten).
KNOWN_FAILURES: dict[tuple[str, str], str] = {}


class _Timeout(BaseException):
    """A command that took the bad value and ran: stopped, counted as accepted."""


def _bad_values(tp: typing.Any) -> list[str]:
    from activerir.cliargs import _base_type

    base, _ = _base_type(tp)
    if typing.get_origin(base) is tuple:
        return ["", ",", "nan,nan", "1,x", "-1e9,5", "1,2,3,4,5", "inf,-inf,0", "-0.05,2.5"]
    if base is bool:
        return []
    if base is int:
        return ["-1", "0", "abc", "1.5", "nan", "", "-99", "1e3"]
    if base is float:
        return ["nan", "inf", "-1", "x", "", "1e400", "-0"]
    return ["", "nowhere", "/nonexistent/dir/x", "-", "a,b", "..", "x.npz", "x.glb", "x.json",
            "tiny-train-000-apartment", "0/0", "-1/2", "3/2"]


def _cli_cases(rng: np.random.Generator, commands: dict) -> typing.Iterator[list[str]]:
    names = sorted(commands)
    while True:
        name = names[int(rng.integers(len(names)))]
        cls, _, _, positional = commands[name]
        hints = typing.get_type_hints(cls)
        fields = [f for f in dataclasses.fields(cls) if hints[f.name] is not bool
                  and (name, f.name) not in KNOWN_FAILURES]
        argv = [name]
        if "profile" in hints:
            argv += ["--profile", "tiny"]
        for f in dataclasses.fields(cls):
            if f.name in positional:
                argv.append("tiny-train-000-apartment")
        picks = rng.choice(len(fields), size=min(len(fields), int(rng.integers(1, 3))),
                           replace=False) if fields else []
        for i in picks:
            f = fields[int(i)]
            values = _bad_values(hints[f.name])
            if not values:
                continue
            value = values[int(rng.integers(len(values)))]
            if f.name in positional:
                argv[argv.index("tiny-train-000-apartment")] = value
            elif rng.random() < 0.5:
                argv.append(f"--{f.name.replace('_', '-')}={value}")
            else:
                argv += [f"--{f.name.replace('_', '-')}", value]
        if rng.random() < 0.15:
            argv.insert(int(rng.integers(1, len(argv) + 1)),
                        ["--bogus", "extra", "--=", "-x", "--profile"][int(rng.integers(5))])
        yield argv


def fuzz_cli(seconds: float, seed: int, cases: float = float("inf"),
             per_case: float = 4.0) -> dict[str, object]:
    from activerir import cli

    cli._register_extra()
    rng = np.random.default_rng(seed)
    counts = {"tried": 0, "exit_1": 0, "exit_2": 0, "accepted": 0, "ran_long": 0, "failed": 0}
    failures: list[str] = []

    def alarm(*_: object) -> None:
        raise _Timeout

    signal.signal(signal.SIGALRM, alarm)
    t0 = time.perf_counter()
    old = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)  # every default output folder (data, runs, demo_out) lands here
        try:
            for argv in _cli_cases(rng, cli.COMMANDS):
                if time.perf_counter() - t0 > seconds or counts["tried"] >= cases:
                    break
                case = f"case {counts['tried']}: activerir {' '.join(map(repr, argv))}"
                _say(case)
                counts["tried"] += 1
                err = io.StringIO()
                signal.setitimer(signal.ITIMER_REAL, per_case)
                try:
                    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                        code = cli.main(argv)
                    counts["accepted" if code == 0 else "failed"] += 1
                except _Timeout:
                    counts["ran_long"] += 1
                except SystemExit as exc:
                    signal.setitimer(signal.ITIMER_REAL, 0)
                    if exc.code in (0, None):
                        counts["accepted"] += 1
                    elif exc.code == 2 and "error:" in err.getvalue():
                        counts["exit_2"] += 1
                    elif isinstance(exc.code, str) and exc.code.strip():
                        counts["exit_1"] += 1
                    else:
                        counts["failed"] += 1
                        failures.append(f"{case}\nexit {exc.code!r}, stderr {err.getvalue()!r}")
                except Exception:  # noqa: BLE001 - a traceback is what we look for
                    counts["failed"] += 1
                    failures.append(case + "\n" + traceback.format_exc())
                finally:
                    signal.setitimer(signal.ITIMER_REAL, 0)
        finally:
            os.chdir(old)
    counts["passed"] = counts["tried"] - counts["failed"]
    return {"mode": "cli", **counts, "seconds": round(time.perf_counter() - t0, 1),
            "failures": failures[:5],
            "not_fuzzed": {f"{c} --{f}": why for (c, f), why in KNOWN_FAILURES.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("engine", "cli"))
    parser.add_argument("--seconds", type=float, default=float("inf"),
                        help="stop after this many seconds (default: no limit)")
    parser.add_argument("--cases", type=int, default=None,
                        help="stop after this many cases (default: no limit)")
    parser.add_argument("--seed", type=int, default=0)
    a = parser.parse_args(argv)
    if a.cases is None and a.seconds == float("inf"):
        parser.error("give --cases, --seconds or both")
    cases = float("inf") if a.cases is None else a.cases
    result = (fuzz_engine if a.mode == "engine" else fuzz_cli)(a.seconds, a.seed, cases)
    print(json.dumps(result), flush=True)
    return 0 if result["failed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
