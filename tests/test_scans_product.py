"""Issue 22, downstream: an imported scan explored by a policy, its context rendered (one
source and a two-source mix) and mapped, and episodes run on it through gymnasium."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scan_flat import ROOM_A, ROOM_B, write_scannet
from scipy.io import wavfile

from activerir.cli import main
from activerir.product.room import load_context

POLICY = Path(__file__).parents[1] / "src/activerir/assets/weights/policy-cpu.pt"


@pytest.fixture(scope="module")
def explored(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A policy episode on the imported flat (ScanNet files), and a dry file."""
    folder = tmp_path_factory.mktemp("explore")
    scan = write_scannet(folder)
    out = folder / "room.acx"
    assert main(["explore", "--scene", str(scan), "--profile", "tiny", "--agent", str(POLICY),
                 "--time-budget", "20", "--sample-budget", "4", "--out", str(out)]) == 0
    assert main(["test-signal", "--out", str(folder / "dry.wav")]) == 0
    return out, folder


def test_a_policy_explores_an_imported_scan(explored: tuple[Path, Path]) -> None:
    out, _ = explored
    room = load_context(out)
    assert room.meta["agent"] == "policy-cpu" and len(room.context) >= 1
    assert room.meta["scene"]["source"] == "built on the spot"
    assert room.scene.meta["format"] == "scannet"  # re-imported, digest checked
    assert out.with_suffix(".png").exists()


def test_render_mixes_two_sources_as_the_sum_of_their_renders(
        explored: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out, folder = explored
    dry = folder / "dry.wav"
    rate, x = wavfile.read(dry)
    half = folder / "dry_half.wav"  # a second, different dry signal
    wavfile.write(half, rate, (0.5 * np.roll(x, 4000)).astype(np.float32))
    rcv = f"--receiver={ROOM_B[0] - 1.0},{ROOM_B[1] + 0.7},90"
    renders = []
    for src, audio, name in (((ROOM_A,), str(dry), "a"), (((*ROOM_B,),), str(half), "b"),
                             ((ROOM_A, ROOM_B), f"{dry},{half}", "mix")):
        flat = ",".join(f"{v}" for xy in src for v in xy)
        capsys.readouterr()
        assert main(["render", "--context", str(out), f"--source={flat}", rcv, "--out",
                     str(folder / f"rir_{name}.wav"), "--audio", audio, "--out-audio",
                     str(folder / f"wet_{name}.wav")]) == 0
        summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        wet = wavfile.read(folder / f"wet_{name}.wav")[1].T.astype(np.float64)
        renders.append(wet / summary["wet_gain"])  # undo the one normalising gain
    a, b, mixed = renders
    total = np.zeros_like(mixed)
    total[:, :a.shape[1]] += a
    total[:, :b.shape[1]] += b
    assert np.abs(a).max() > 0 and np.abs(b).max() > 0
    np.testing.assert_allclose(mixed, total, atol=1e-5 * np.abs(total).max())
    assert (folder / "rir_mix.1.wav").exists() and (folder / "rir_mix.2.wav").exists()
    with pytest.raises(SystemExit, match="2 source\\(s\\) need one dry file each, got 1"):
        main(["render", "--context", str(out), f"--source={ROOM_A[0]},{ROOM_A[1]},6,1.8", rcv,
              "--out", str(folder / "x.wav"), "--audio", str(dry), "--out-audio",
              str(folder / "y.wav")])
    assert not (folder / "y.wav").exists()


def test_acoustic_map_of_an_explored_scan(explored: tuple[Path, Path],
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out, folder = explored
    capsys.readouterr()
    assert main(["acoustic-map", "--context", str(out), f"--source={ROOM_A[0]},{ROOM_A[1]}",
                 "--renders", "1", "--out", str(folder / "map.png")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["nodes"] >= 10 and np.isfinite(summary["pearson_r"])
    assert (folder / "map.png").exists() and (folder / "map.json").exists()


def test_gym_episodes_on_an_imported_scan(explored: tuple[Path, Path]) -> None:
    """The documented way: the scan's episode data built on the spot, passed as ``scenes``."""
    from activerir.product.explore import build_on_the_spot
    from activerir.scenes.resolve import resolve_scene

    _, folder = explored
    data = build_on_the_spot(resolve_scene(str(folder / "scene0000_00_vh_clean_2.ply")), "tiny")
    env = gym.make("activerir/ActiveAcousticSampling-v0", scenes=[data], time_budget=5,
                   sample_budget=2, reward={"acoustic": 0.0, "final": 0.0})
    obs, info = env.reset(seed=1)
    assert env.unwrapped.scene_ids == ["scene0000_00_vh_clean_2"]
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and np.isfinite(reward)
    env.close()


def test_explore_refuses_an_open_scan_and_closes_it_on_request(tmp_path: Path) -> None:
    scan = write_scannet(tmp_path, ceiling=False)
    args = ["explore", "--scene", str(scan), "--profile", "tiny", "--time-budget", "8",
            "--sample-budget", "2", "--out", str(tmp_path / "room.acx")]
    with pytest.raises(SystemExit, match=r"is not closed.*escape the mesh.*--close"):
        main(args)
    assert not (tmp_path / "room.acx").exists()
    with pytest.warns(UserWarning, match="closed for rendering"):
        assert main([*args, "--close"]) == 0
    room = load_context(tmp_path / "room.acx")
    assert room.meta["scene"]["import"] == {"close": True}
    with pytest.warns(UserWarning, match="closed for rendering"):
        assert room.scene.meta["closed_by"]["ceiling_m2"] > 20  # re-imported closed
