"""The headroom benchmark (activerir eval-headroom) on the tiny dataset, with the real engine's
low-noise ground truth and the committed FS-RIR."""

from __future__ import annotations

import json

import numpy as np

from activerir.data.acoustic_model import Queries
from activerir.data.contexts import echo_mags, random_context_indices
from activerir.env.models import NearestEchoModel
from activerir.env.rewards import query_errors
from activerir.evaluation.headroom import farthest_point_indices, greedy_oracle_indices


def test_farthest_point_spread_is_wider_than_random(tiny_data) -> None:
    d = tiny_data["test"][0]
    size = 5

    def min_gap(idx: np.ndarray) -> float:
        nodes = np.asarray(idx) // 4
        g = d.geodesic[np.ix_(nodes, nodes)].astype(float)
        return float(g[~np.eye(len(nodes), dtype=bool)].min())

    spread = farthest_point_indices(d, size, seed=0)
    assert len(set(spread.tolist())) == size
    rand = [min_gap(random_context_indices(d, size, 0, 0, r)) for r in range(10)]
    assert min_gap(spread) >= max(rand), (min_gap(spread), rand)


def test_greedy_oracle_beats_random_contexts_on_the_queries_it_selects_on(tiny_data) -> None:
    d = tiny_data["test"][0]
    model = NearestEchoModel(spec_profile=d.spec_profile)
    mags = echo_mags(d)
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.data.contexts import context_from_indices

    q = Queries(d.pool_src[:30], d.pool_rcv[:30])
    target = stft_mag(d.pool_wave[:30].astype(np.float32), d.spec_profile).numpy()

    def err(idx: np.ndarray) -> float:
        return float(query_errors(model.predict(context_from_indices(d, idx, mags), q),
                                  target).mean())

    oracle = greedy_oracle_indices(d, model, 4, candidates=12, queries=30, seed=0, echo_mag=mags)
    assert len(set(oracle.tolist())) == 4
    rand = [err(random_context_indices(d, 4, 0, 0, r)) for r in range(8)]
    assert err(oracle) < np.mean(rand), (err(oracle), rand)


def test_eval_headroom_command_on_the_tiny_profile(tiny_root, tmp_path) -> None:
    from activerir.cli import main

    out = tmp_path / "headroom.json"
    rc = main(["eval-headroom", "--model", "default", "--split", "test", "--profile", "tiny",
               "--root", str(tiny_root), "--context-sizes", "1,2,4",
               "--contexts-per-scene", "1", "--budget", "4", "--oracle-candidates", "4",
               "--json", str(out), "--plot", str(tmp_path / "headroom.png"), "--no-progress"])
    assert rc == 0
    rep = json.loads(out.read_text())
    for key in ("gt_residual_over_fsrir4", "fsrir4_over_single_render", "fsrir4_over_fsrir1",
                "fsrir4_over_fsrir1", "oracle4_over_random4"):
        assert np.isfinite(rep[key]) and rep[key] > 0, (key, rep[key])
    s = rep["summary"]
    # the ground truth's own noise is well below one render's distance from it
    assert s["gt_residual"] < s["single_render"] < 2 * s["noise_floor"]
    assert set(s["random_curves"]) == {"renderer", "nearest echo", "mean echo"}
    assert (tmp_path / "headroom.md").read_text().startswith("# Headroom")
    assert (tmp_path / "headroom.png").stat().st_size > 10_000
