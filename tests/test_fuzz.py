"""Issue 12's fuzzing, bounded for CI: random poses in random generated scenes and in the
imported flat never crash the engine, random bad arguments to every CLI command end with
exit status 1 or 2 and a message, never a traceback.

Each mode runs ``tests/fuzz.py`` in a subprocess (a segfault fails the test, naming the last
case) for a fixed number of cases at a fixed seed (``CASES``; ``ACTIVERIR_FUZZ_CASES`` overrides
both modes), so every machine tries the same cases: a time bound let a faster machine reach
cases a slower one never did. For a long run by hand, bounded by time instead:
``ACTIVERIR_FUZZ_SECONDS=600 pytest tests/test_fuzz.py -s``. Counts are printed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ = Path(__file__).resolve().parent / "fuzz.py"
SECONDS = os.environ.get("ACTIVERIR_FUZZ_SECONDS")
#: cases per mode in CI: about 40 s each on a shared 2-core machine (1,594 engine cases in 40 s,
#: 94 CLI cases in 35 s, measured)
CASES = {"engine": 1500, "cli": 120}


def run_fuzz(mode: str) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("ACTIVERIR_TRACEBACK", None)
    if SECONDS:
        bound, timeout = ["--seconds", SECONDS], float(SECONDS) + 120
    else:
        cases = int(os.environ.get("ACTIVERIR_FUZZ_CASES", CASES[mode]))
        bound, timeout = ["--cases", str(cases)], 900.0
    proc = subprocess.run([sys.executable, str(FUZZ), mode, *bound],
                          capture_output=True, text=True, timeout=timeout, env=env)
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode in (0, 1) and lines and lines[-1].startswith("{"), (
        f"the {mode} fuzzer died (exit {proc.returncode}) at: {lines[-1] if lines else '-'}\n"
        f"{proc.stderr[-3000:]}")
    result = json.loads(lines[-1])
    print(f"\nfuzz {mode}: " + json.dumps({k: v for k, v in result.items() if k != "failures"}))
    return result


@pytest.mark.parametrize("mode", ["engine", "cli"])
def test_fuzz_never_crashes(mode: str) -> None:
    result = run_fuzz(mode)
    assert result["failed"] == 0, "\n\n".join(result["failures"])
    expected = int(os.environ.get("ACTIVERIR_FUZZ_CASES", CASES[mode]))
    assert result["tried"] >= 20 if SECONDS else result["tried"] == expected
    assert result["passed"] == result["tried"]
    if mode == "engine":  # the poses reach the engine, not only the checks
        assert result["rendered"] >= 5 and result["refused"] >= 5
    else:
        assert result["exit_1"] >= 5 and result["exit_2"] >= 5
