"""``activerir rollout`` on the real tiny dataset: every baseline, one JSON and one PNG per
episode, a summary table on stdout, and the recorded final error recomputed from the dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from activerir.acoustics.spectrogram import stft_mag
from activerir.agents import BASELINES
from activerir.cli import main
from activerir.env import Context, NearestEchoModel, Queries


def final_error(scene, echo_index: list[int]) -> float:
    """NearestEchoModel's STFT L1 on the scene's evaluation queries against their low-noise
    ground truth (the mean of the two stored half-means), from the raw dataset."""
    prof = scene.spec_profile
    idx = np.asarray(echo_index)
    echoes = scene.echo.reshape(-1, 2, scene.echo.shape[-1])[idx].astype(np.float32)
    ctx = Context(poses=scene.echo_poses[idx], echo_mag=stft_mag(echoes, prof).numpy(),
                  rgb=scene.rgb.reshape(-1, *scene.rgb.shape[2:])[idx],
                  depth=scene.depth.reshape(-1, *scene.depth.shape[2:])[idx])
    pred = NearestEchoModel(prof).predict(ctx, Queries(scene.eval_src, scene.eval_rcv))
    gt = 0.5 * (scene.eval_mag_a.astype(np.float32) + scene.eval_mag_b.astype(np.float32))
    return float(np.abs(pred - gt).mean())


def test_rollout_command_runs_every_baseline(tiny_root, tiny_data, tmp_path, capsys):
    t, n, episodes = 16, 4, 2
    rc = main(["rollout", "--agent", "all", "--split", "test", "--episodes", str(episodes),
               "--out", str(tmp_path), "--profile", "tiny", "--root", str(tiny_root),
               "--time-budget", str(t), "--sample-budget", str(n)])
    assert rc == 0
    out = capsys.readouterr().out
    scenes = {s.scene_id: s for s in tiny_data["test"]}
    for name in BASELINES:
        assert f"{name:<9} all (mean)" in out  # the summary table's last row per agent
        for i in range(episodes):
            rec = json.loads((tmp_path / name / f"episode_{i:03d}.json").read_text())
            assert rec["agent"] == name and rec["seed"] == i and rec["scene_id"] in scenes
            assert len(rec["trajectory"]) == t + 1 and len(rec["steps"]) == t
            assert {"acoustic", "coverage", "novelty", "final"} == set(
                rec["steps"][0]["reward_components"])
            assert rec["return"] == pytest.approx(sum(s["reward"] for s in rec["steps"]))
            samples = rec["samples"]
            assert 1 <= len(samples["step"]) <= n
            sampled = [j for j, s in enumerate(rec["steps"]) if s["action"] % 2][:n]
            assert samples["step"] == sampled  # Sample actions beyond N act as Skip
            for step, pose in zip(samples["step"], samples["poses"], strict=True):
                np.testing.assert_allclose(pose, rec["trajectory"][step])  # before the move
            assert rec["model"] == "NearestEchoModel"
            assert rec["final_error"] == pytest.approx(
                final_error(scenes[rec["scene_id"]], samples["echo_index"]), rel=1e-4)
            png = Image.open(tmp_path / name / f"episode_{i:03d}.png")
            assert png.format == "PNG" and png.size[0] > 400 and png.size[1] > 300
            pixels = np.asarray(png.convert("RGB"))
            assert pixels.std() > 20  # a picture, not a blank canvas
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert len(summary["episodes"]) == episodes


def test_rollout_command_rejects_an_unknown_agent(tiny_root, tmp_path):
    with pytest.raises(SystemExit, match="'walker' is not a baseline.*frontier"):
        main(["rollout", "--agent", "walker", "--profile", "tiny", "--root", str(tiny_root),
              "--out", str(tmp_path)])
