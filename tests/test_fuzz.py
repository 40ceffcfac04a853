"""Issue 12's fuzzing, bounded for CI: random poses in random generated scenes and in the
imported flat never crash the engine, random bad arguments to every CLI command end with
exit status 1 or 2 and a message, never a traceback.

Each mode runs ``tests/fuzz.py`` in a subprocess (a segfault fails the test, naming the last
case) for ``ACTIVERIR_FUZZ_SECONDS`` seconds (default 40; for a long run by hand, e.g.
``ACTIVERIR_FUZZ_SECONDS=600 pytest tests/test_fuzz.py -s``). Counts are printed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ = Path(__file__).resolve().parent / "fuzz.py"
SECONDS = float(os.environ.get("ACTIVERIR_FUZZ_SECONDS", "40"))


def run_fuzz(mode: str) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("ACTIVERIR_TRACEBACK", None)
    proc = subprocess.run([sys.executable, str(FUZZ), mode, "--seconds", str(SECONDS)],
                          capture_output=True, text=True, timeout=SECONDS + 120, env=env)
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
    assert result["tried"] >= 20 and result["passed"] == result["tried"]
    if mode == "engine":  # the poses reach the engine, not only the checks
        assert result["rendered"] >= 5 and result["refused"] >= 5
    else:
        assert result["exit_1"] >= 5 and result["exit_2"] >= 5
