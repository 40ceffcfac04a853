"""``activerir eval-agents`` on the tiny data: seeded episodes, error curves, table and plot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from activerir.cli import main
from activerir.evaluation.agents_eval import EvalAgentsArgs, evaluate_agents
from activerir.io import write_json_atomic


def _args(tiny_root, **kw) -> EvalAgentsArgs:
    base = dict(agents="uniform,greedy", profile="tiny", root=str(tiny_root), model="nearest",
                episodes_per_scene=2, time_budget=12, sample_budget=3)
    return EvalAgentsArgs(**{**base, **kw})


def test_curves_change_only_when_a_sample_is_taken(tiny_root) -> None:
    rep = evaluate_agents(_args(tiny_root), progress=False)
    uniform = rep["agents"]["uniform"]
    assert len(uniform["episodes"]) == 2
    for ep in uniform["episodes"]:
        curve = np.asarray(ep["curve"])
        assert len(curve) == 13 and curve[-1] == pytest.approx(ep["final_error"])
        # uniform samples at steps 0, 4, 8 (every T / N = 4): known after steps 1, 5, 9
        # exactly there (issue 13: a flat curve, the final error at every step, passed a
        # subset check): each new sample moves the nearest-echo prediction
        changes = np.flatnonzero(np.diff(curve) != 0) + 1
        assert changes.tolist() == [1, 5, 9] and ep["samples"] == 3
        assert curve[0] != curve[-1]
    greedy = rep["agents"]["greedy"]["episodes"]
    for e in greedy:  # greedy samples on its first three steps and is then done (a sample
        # can leave the nearest echo of every query unchanged, so not each of them shows)
        changes = np.flatnonzero(np.diff(e["curve"]) != 0) + 1
        assert changes[0] == 1 and set(changes) <= {1, 2, 3} and e["samples"] == 3
    again = evaluate_agents(_args(tiny_root), progress=False)
    assert again["agents"]["uniform"]["episodes"] == uniform["episodes"]  # seeded


def test_command_writes_table_json_and_plot(tiny_root, tmp_path, capsys) -> None:
    out = tmp_path / "res" / "agents"
    assert main(["eval-agents", "--agents", "random", "--profile", "tiny", "--root",
                 str(tiny_root), "--model", "nearest", "--episodes-per-scene", "1",
                 "--time-budget", "8", "--sample-budget", "2", "--out", str(out)]) == 0
    assert "| random |" in capsys.readouterr().out
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["kind"] == "activerir-agents-eval" and "config_hash" in rep
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    assert "| agent |" in out.with_suffix(".md").read_text()


def test_a_file_without_episode_curves_is_smaller_and_reused_as_is(tiny_root, tmp_path,
                                                                   capsys) -> None:
    """--no-episode-curves keeps each agent's mean curve and every episode's final error, and
    a later run keeps its agents (the same episodes) instead of running them again."""
    out = tmp_path / "lean"
    flags = ["--profile", "tiny", "--root", str(tiny_root), "--model", "nearest",
             "--episodes-per-scene", "1", "--time-budget", "8", "--sample-budget", "2"]
    assert main(["eval-agents", "--agents", "uniform", *flags, "--no-episode-curves",
                 "--threads", "1", "--out", str(out)]) == 0
    lean = json.loads(out.with_suffix(".json").read_text())["agents"]["uniform"]
    assert lean["episodes"] and all("curve" not in e and e["final_error"] > 0
                                    for e in lean["episodes"])
    assert len(lean["curve_mean"]) == 9
    again = evaluate_agents(_args(tiny_root, agents="uniform,greedy", episodes_per_scene=1,
                                  time_budget=8, sample_budget=2, out=str(tmp_path / "b"),
                                  reuse_from=str(out.with_suffix(".json"))), progress=False)
    assert again["reused"] == ["uniform"]
    assert again["agents"]["uniform"]["final_error_mean"] == lean["final_error_mean"]
    with pytest.raises(ValueError, match="--threads -1"):
        evaluate_agents(_args(tiny_root, threads=-1), progress=False)


def test_bad_agent_names_are_refused(tiny_root, tmp_path) -> None:
    with pytest.raises(ValueError, match="agent 'smart'.*random"):
        evaluate_agents(_args(tiny_root, agents="smart"), progress=False)
    with pytest.raises(ValueError, match="no such policy checkpoint"):
        evaluate_agents(_args(tiny_root, agents=str(tmp_path / "p.pt")), progress=False)
    # results go by label: two runs of one name, each its last.pt, would be one row
    import shutil

    from activerir.models.pretrained import DEFAULT_POLICY

    runs = [tmp_path / where / "policy-x" for where in ("a", "b")]
    for run in runs:
        run.mkdir(parents=True)
        shutil.copy(DEFAULT_POLICY, run / "last.pt")
    with pytest.raises(ValueError, match="both be reported as 'policy-x-last'"):
        evaluate_agents(_args(tiny_root, agents=",".join(str(r / "last.pt") for r in runs)),
                        progress=False)


def test_privileged_oracle_follows_frontier_and_reads_the_ground_truth(tiny_root) -> None:
    """``oracle`` (the imitation teacher as an eval agent) moves as frontier does and only
    chooses when to sample, from the renderer's error on the reward queries."""
    rep = evaluate_agents(_args(tiny_root, agents="frontier,oracle", time_budget=30,
                                sample_budget=4), progress=False)
    front, orac = (rep["agents"][k]["episodes"] for k in ("frontier", "oracle"))
    for f, o in zip(front, orac, strict=True):
        assert o["explored_area"] == f["explored_area"] and o["samples"] == 4
    assert [e["curve"] for e in front] != [e["curve"] for e in orac]
    with pytest.raises(ValueError, match="agent 'oracl'"):
        evaluate_agents(_args(tiny_root, agents="oracl"), progress=False)
    # oracle-reach walks where it samples best: its budget spent, no move into a wall
    reach = evaluate_agents(_args(tiny_root, agents="oracle-reach", time_budget=30,
                                  sample_budget=4), progress=False)
    for e in reach["agents"]["oracle-reach"]["episodes"]:
        assert e["samples"] == 4 and e["collisions"] == 0


def test_agents_of_the_same_episodes_are_reused_and_stale_ones_run_again(tiny_root,
                                                                         tmp_path) -> None:
    """An earlier OUT.json's agents are kept when the episodes, renderer and data are the
    same; other budgets, seeds, pose noise or --no-reuse run every agent again."""
    out = str(tmp_path / "agents")
    first = evaluate_agents(_args(tiny_root, agents="uniform", out=out), progress=False)
    write_json_atomic(out + ".json", first)
    both = evaluate_agents(_args(tiny_root, agents="uniform,greedy", out=out), progress=False)
    assert both["reused"] == ["uniform"]
    assert both["agents"]["uniform"]["episodes"] == first["agents"]["uniform"]["episodes"]
    # a doctored file proves the kept episodes are read, not recomputed
    first["agents"]["uniform"]["episodes"][0]["final_error"] = -1.0
    write_json_atomic(out + ".json", first)
    kept = evaluate_agents(_args(tiny_root, agents="uniform", out=out), progress=False)
    assert kept["agents"]["uniform"]["episodes"][0]["final_error"] == -1.0
    write_json_atomic(out + ".json", both)
    other = str(tmp_path / "other")
    picked = evaluate_agents(_args(tiny_root, agents="uniform,greedy", out=other,
                                   reuse_from=out + ".json"), progress=False)
    assert picked["reused"] == ["uniform", "greedy"]  # from the other run's file
    with pytest.raises(ValueError, match="--reuse-from .*missing.json: no such file"):
        evaluate_agents(_args(tiny_root, out=other, reuse_from=str(tmp_path / "missing.json")),
                        progress=False)
    for change in ({"seed": 5}, {"sample_budget": 2}, {"reuse": False}, {"pose_noise": True}):
        again = evaluate_agents(_args(tiny_root, agents="uniform", out=out, **change),
                                progress=False)
        assert again["reused"] == [] and again["agents"]["uniform"]["episodes"][0][
            "final_error"] > 0, change


def test_pose_noise_moves_a_map_reading_agent_and_is_seeded(tiny_root, tmp_path) -> None:
    """Frontier plans on the map it pastes at its pose readings: noisy raw readings change its
    episodes; the same seeds give the same noisy episodes; with the default pose estimate
    (the lattice) the noise is undone and the episodes are the clean ones."""
    def run(noise: bool, estimate: str = "reading") -> list[dict]:
        return evaluate_agents(_args(tiny_root, agents="frontier", pose_noise=noise,
                                     pose_estimate=estimate, time_budget=30,
                                     out=str(tmp_path / f"n{noise}{estimate}")),
                               progress=False)["agents"]["frontier"]["episodes"]

    clean, noisy, again = run(False), run(True), run(True)
    assert noisy == again
    assert [e["curve"] for e in clean] != [e["curve"] for e in noisy]
    assert EvalAgentsArgs().pose_estimate == "lattice"
    assert [e["curve"] for e in run(True, "lattice")] == [e["curve"] for e in clean]


def test_regression_the_corrector_and_its_base_never_share_episodes() -> None:
    """Episodes scored by the default renderer (the level corrector over the committed FS-RIR)
    and by that FS-RIR alone were keyed by the FS-RIR file's digest alike, so one could be
    reused for the other; the corrector's key now holds its own file's digest too."""
    from activerir.evaluation.agents_eval import EvalAgentsArgs, episodes_key
    from activerir.models.pretrained import default_weights

    level = episodes_key(EvalAgentsArgs(model="default"), [])
    alone = episodes_key(EvalAgentsArgs(model="fsrir"), [])
    assert level != alone
    assert alone == episodes_key(EvalAgentsArgs(model=str(default_weights())), [])
    assert episodes_key(EvalAgentsArgs(model="nearest"), []) not in (level, alone)


def test_eval_noise_splits_the_cost_and_the_lattice_estimate_undoes_it(tiny_root, tmp_path
                                                                       ) -> None:
    """Frontier (it plans on the map it pastes at its pose readings) under the settings of
    ``eval-noise``: noise changes its episodes; with the lattice estimate it sees its exact
    pose, so its episodes and errors are the clean ones even with the renderer given its
    believed poses; the two shares add up to the total; bad settings are refused."""
    from activerir.evaluation.noise import EvalNoiseArgs, evaluate_noise, markdown

    a = EvalNoiseArgs(agent="frontier", profile="tiny", root=str(tiny_root), model="nearest",
                      episodes_per_scene=2, time_budget=30, sample_budget=4,
                      settings=("clean", "behaviour", "believed", "lattice"),
                      out=str(tmp_path / "noise"))
    rep = evaluate_noise(a, progress=False)
    s = rep["summary"]
    fin = s["final_error"]
    assert fin["lattice"] == fin["clean"]
    assert fin["behaviour"] != fin["clean"]
    sh = s["shares"]
    assert sh["behaviour"] + sh["renderer_poses"] == pytest.approx(sh["total_cost"])
    assert "| lattice |" in markdown(rep) and (tmp_path / "noise" / "believed.json").exists()
    with pytest.raises(ValueError, match="--settings"):
        evaluate_noise(EvalNoiseArgs(settings=("clean", "wind")), progress=False)
    with pytest.raises(ValueError, match="--settings"):
        evaluate_noise(EvalNoiseArgs(settings=("behaviour",)), progress=False)
