"""``activerir reproduce --quick``: the report pipeline on the tiny data, and its statistics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from activerir.cli import main
from activerir.evaluation.agents_eval import paired_stats, settle_step, steps_to_reach
from activerir.evaluation.reproduce import ABLATIONS, samples_to_match


def test_quick_report_has_both_tables_figures_and_claims(tiny_root, tmp_path, capsys) -> None:
    out = tmp_path / "report"
    assert main(["reproduce", "--quick", "--root", str(tiny_root), "--out", str(out),
                 "--no-progress"]) == 0
    assert "README.md" in capsys.readouterr().out
    text = (out / "README.md").read_text()
    for heading in ("## Summary", "## Table I", "## Table II", "## Figures", "## Headroom"):
        assert heading in text
    for fig in ("fig3_error_vs_step.png", "fig4_random_samples.png", "headroom.png"):
        assert (out / fig).read_bytes()[:4] == b"\x89PNG" and f"({fig})" in text or \
            fig == "headroom.png"
    res = json.loads((out / "results.json").read_text())
    assert res["kind"] == "activerir-reproduce" and res["args"]["profile"] == "tiny"
    # Table I: every baseline ran the same number of episodes; Table II lists every ablation,
    # those without weights as not trained
    assert {"random", "forward", "greedy", "uniform", "frontier"} <= set(res["table_i"])
    assert set(res["table_ii"]) == set(ABLATIONS)
    untrained = [k for k, v in res["table_ii"].items() if v is None]
    # the summary judges Table II's order and the noise row from the numbers above
    t2 = {k: v for k, v in res["table_ii"].items() if v is not None}
    if len(t2) > 1 and "ActiveRIR (V+N+A)" in t2:
        top = min(t2, key=t2.__getitem__)
        row = next(ln for ln in text.splitlines() if "Table II's best row" in ln)
        assert f"best: {top} {t2[top] * 1e3:.2f}" in row
        assert row.endswith("| holds |") == (top == "ActiveRIR (V+N+A)")
    assert "| pose and actuation noise costs ActiveRIR little" in text
    assert text.count("not trained") == len(untrained)
    if t2:  # the report names the best row, and each trained row's budget from its card
        top = min(t2, key=t2.__getitem__)
        assert f"The best row: {top} ({t2[top] * 1e3:.3f}e-3)." in text
    for label, steps in res["table_ii_steps"].items():
        assert label in t2 and (steps is None or steps > 0)
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| {label} |"))
        if steps is not None:
            assert f"| {steps:,} |" in row
        # each trained row says when its error settles, within the episode
        assert 0 <= res["table_ii_settle"][label] <= res["args"]["time_budget"]
        assert f"| {res['table_ii_settle'][label]} |" in row
    # every number in the table is the one measured: the random agent's row
    assert f"| random | {res['table_i']['random'] * 1e3:.3f} |" in text
    # the renderer curve has one value per context size, and it falls from 1 sample
    assert res["fig4"]["sizes"] == [1, 2, 5]
    assert res["fig4"]["stft_l1"][-1] < res["fig4"]["stft_l1"][0]
    assert set(res["headroom"]["ratios"]) >= {"oracle5_over_random5", "fsrir5_over_fsrir1"}
    # each committed policy (the full reward's and the trained ablations') against each
    # baseline, paired, with what the policy issue asks
    from activerir.evaluation.reproduce import ablation_weights, policy_weights

    assert len(res["table_ii_agents"]) == len(ablation_weights("")) >= len(policy_weights(""))
    assert set(res["policies"]) == {res["activerir_agent"], *res["table_ii_agents"].values()}
    for pol in res["policies"].values():
        assert {"random", "forward", "greedy", "uniform", "frontier"} <= set(pol["paired"])
        assert pol["ratio_to_random"] == pytest.approx(
            pol["final_error_mean"] / res["table_i"]["random"])
        for s in pol["paired"].values():
            assert s["ci95_low"] <= s["mean"] <= s["ci95_high"] and s["episodes"] == 2
    # the robustness row: the same episodes with pose and actuation noise, paired
    nz = res["pose_noise"]
    assert "## Pose and actuation noise" in text and nz["noise"]["actuation_xy"] > 0
    assert nz["paired"]["episodes"] == res["episodes_per_agent"]
    assert nz["paired"]["mean"] == pytest.approx(nz["noisy"] - nz["clean"])
    # the whole system: the lattice estimate, the renderer given the agent's own poses
    assert nz["pose_estimate"] == "lattice" and nz["context_poses"] == "reading"
    assert "its lattice estimate, the renderer given those poses" in text
    # best and worst episodes drawn; run again, each repeats the evaluation's episode
    pics = res["episode_pictures"]
    assert set(pics) == {"best", "worst"}
    assert pics["best"]["final_error"] <= pics["worst"]["final_error"]
    for e in pics.values():
        assert (out / e["file"]).read_bytes()[:4] == b"\x89PNG" and f"({e['file']})" in text
        assert e["rerun_final_error"] == pytest.approx(e["final_error"], rel=1e-5)
    # Fig. 4 left: a NAF on the policy's context and one on Random's, the same episode
    nf = res["fig4_naf"]
    assert nf["episodes"] == 1 and (out / nf["figure"]).read_bytes()[:4] == b"\x89PNG"
    assert f"({nf['figure']})" in text and "NAF fitted on ActiveRIR's samples" in text
    a, b = nf["rows"]["activerir"][0], nf["rows"]["random"][0]
    assert (a["scene_id"], a["seed"]) == (b["scene_id"], b["seed"])
    assert 0 < a["final_error"] < 1 and 0 < b["final_error"] < 1
    assert nf["paired"]["mean"] == pytest.approx(a["final_error"] - b["final_error"])
    _rerun_keeps_the_naf_fits(res, out, tiny_root)


def _rerun_keeps_the_naf_fits(res, out, tiny_root) -> None:
    """A second run over the same episodes takes the fits from OUT/fig4_naf.json (no NAF is
    fitted: for_scene raising proves it), and a corrupt file is fitted again, not used."""
    from dataclasses import fields

    from activerir.data.build import load_split
    from activerir.evaluation import reproduce as rp
    from activerir.models.acoustic import NAFContextModel

    args = rp._resolved(rp.ReproduceArgs(**{f.name: res["args"][f.name] for f in fields(
        rp.ReproduceArgs) if f.name != "context_sizes"}))
    report = json.loads((out / "agents.json").read_text())
    weights = rp.policy_weights(args.weights_dir)
    policy = res["activerir_agent"]
    scenes = load_split(args.split, args.profile, str(tiny_root), args.num_scenes)

    def refuse(*_a, **_k):
        raise AssertionError("a NAF was fitted again")

    original = NAFContextModel.for_scene
    NAFContextModel.for_scene = refuse  # type: ignore[method-assign]
    try:
        again = rp._naf_on_contexts(args, report, policy, weights, scenes, out)
    finally:
        NAFContextModel.for_scene = original  # type: ignore[method-assign]
    assert again["rows"] == res["fig4_naf"]["rows"]
    (out / "fig4_naf.json").write_text("{not json")
    fresh = rp._naf_on_contexts(args, report, policy, weights, scenes, out)
    assert fresh["rows"]["random"][0]["final_error"] == pytest.approx(
        res["fig4_naf"]["rows"]["random"][0]["final_error"], rel=1e-4)


def test_paired_statistics() -> None:
    rep = {"agents": {
        "a": {"episodes": [{"final_error": v} for v in (1.0, 2.0, 3.0, 4.0)]},
        "b": {"episodes": [{"final_error": v} for v in (2.0, 2.5, 4.0, 5.5)]}}}
    s = paired_stats(rep, "a", "b")  # differences -1, -0.5, -1, -1.5: mean -1, sd 0.408
    assert s["mean"] == pytest.approx(-1.0) and s["episodes"] == 4
    half = 3.182446 * np.std([-1, -0.5, -1, -1.5], ddof=1) / 2  # t(0.975, 3) sd / sqrt(4)
    assert s["ci95_low"] == pytest.approx(-1.0 - half, rel=1e-5)
    assert s["ci95_high"] == pytest.approx(-1.0 + half, rel=1e-5) and s["ci95_high"] < 0


def test_curve_crossings() -> None:
    assert steps_to_reach([5.0, 4.0, 3.0, 3.0, 2.0], 3.0) == 2
    assert steps_to_reach([5.0, 4.0], 1.0) is None
    # settled from the first step after the last value more than 5% over the final 2.0
    assert settle_step([5.0, 2.2, 2.05, 2.09, 2.0]) == 2
    assert settle_step([5.0, 2.2, 2.05, 2.09, 2.0], within=0.15) == 1
    assert settle_step([2.0, 2.0]) == 0 and settle_step([3.0, 2.0]) == 1
    with pytest.raises(ValueError, match="empty curve"):
        settle_step([])
    with pytest.raises(ValueError, match="fraction"):
        settle_step([1.0], within=0.0)
    # error 8 at 10 samples, 4 at 100: error 6 is reached halfway on the log axis, ~31.6
    assert samples_to_match([1, 10, 100], [10.0, 8.0, 4.0], 6.0) == pytest.approx(10 ** 1.5)
    assert samples_to_match([1, 10], [10.0, 8.0], 2.0) is None
    assert samples_to_match([1, 10], [1.0, 0.5], 2.0) == 1.0


def test_report_curves_are_compacted_and_final_errors_kept() -> None:
    from activerir.evaluation.reproduce import compact_curves

    rep = {"agents": {"a": {"episodes": [{"final_error": 0.0091234567, "curve":
                                          [0.0123456789, 0.0091234567]}]}}}
    ep = compact_curves(rep)["agents"]["a"]["episodes"][0]
    assert ep["curve"] == [0.01235, 0.009123] and ep["final_error"] == 0.0091234567
    assert rep["agents"]["a"]["episodes"][0]["curve"][0] == 0.0123456789  # a copy: kept whole
    # Table II's rows keep only their mean curves in the report
    rep["agents"]["b"] = {"curve_mean": [0.02, 0.01], "episodes": [
        {"final_error": 0.01, "curve": [0.02, 0.01]}]}
    small = compact_curves(rep, curves_of=["a"])["agents"]
    assert "curve" in small["a"]["episodes"][0] and "curve" not in small["b"]["episodes"][0]
    assert small["b"]["curve_mean"] == [0.02, 0.01] and small["b"]["episodes"][0][
        "final_error"] == 0.01


def test_paper_preset_runs_one_step_on_the_cpu(tmp_path, capsys) -> None:
    """--preset paper: the paper's data profile, policy and NAF presets and Fig. 4 sizes, for
    who has GPUs; here its pipeline runs one-step episodes on the tiny scenes rendered with the
    paper's spectrograms and images (the tiny-paper profile), with the nearest-echo renderer
    and the tiny NAF (the paper FS-RIR's forward has its own test in test_models.py; the paper
    NAF's dense prediction, 8M bins of a 512-wide MLP per scene, is GPU work)."""
    import torch

    from activerir.data.build import BuildConfig, build_split
    from activerir.models.policy import ActiveRIRPolicy, PolicyConfig, save_policy

    root, weights, out = tmp_path / "data", tmp_path / "weights", tmp_path / "report"
    base = ["reproduce", "--preset", "paper", "--profile", "tiny-paper", "--root", str(root),
            "--out", str(out), "--no-progress"]
    with pytest.raises(SystemExit, match="committed FS-RIR is the cpu preset's"):
        main(base)
    with pytest.raises(SystemExit, match="name the folder of paper-preset policies"):
        main([*base, "--model", "nearest"])
    with pytest.raises(SystemExit, match="give one of them"):
        main([*base, "--model", "nearest", "--weights-dir", str(weights), "--quick"])
    build_split(BuildConfig(split="test", profile="tiny-paper", root=str(root)))
    weights.mkdir()
    torch.manual_seed(0)
    save_policy(weights / "policy-cpu.pt", ActiveRIRPolicy(PolicyConfig.preset_config("paper")),
                {})
    assert main([*base, "--model", "nearest", "--weights-dir", str(weights),
                 "--episodes-per-scene", "1", "--time-budget", "1", "--sample-budget", "1",
                 "--context-sizes", "1", "--naf-preset", "tiny", "--naf-steps", "1",
                 "--headroom", "off"]) == 0
    res = json.loads((out / "results.json").read_text())
    a = res["args"]
    assert (a["preset"], a["profile"], a["naf_scenes"], a["naf_steps"]) == (
        "paper", "tiny-paper", 12, 1)  # the preset's, where no flag overrides it
    assert res["headroom"] is None and res["table_ii"]["ActiveRIR (V+N+A)"] is not None
    assert res["fig4_naf"]["episodes"] == 1 and res["episodes_per_agent"] == 1
    assert "--preset paper" in (out / "README.md").read_text()
