"""The renderer pipeline end to end on the tiny data: train, resume, evaluate, publish."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from activerir.cli import main
from activerir.data.contexts import context_from_indices, eval_queries
from activerir.evaluation.weights import PublishArgs, publish
from activerir.models.acoustic import FSRIRModel
from activerir.models.checkpoint import load_checkpoint
from activerir.training.renderer import TrainRendererArgs, train_renderer


@pytest.fixture(scope="module")
def run(tiny_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("fsrir")
    args = TrainRendererArgs(preset="tiny", data_profile="tiny", root=str(tiny_root),
                             out=str(out), steps=4, batch=2, max_context=5, queries=8,
                             val_every=2, progress=False, seed=3)
    first = train_renderer(args)
    return args, out, first


def test_training_writes_checkpoints_config_and_history(run):
    args, out, first = run
    assert first["step"] == 4 and not first["stopped_early"]
    assert [h["step"] for h in first["history"]] == [2, 4]
    assert (out / "best.pt").exists() and (out / "last.pt").exists()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["args"]["preset"] == "tiny" and len(cfg["train_scenes"]) == 2
    assert load_checkpoint(out / "last.pt").step == 4


def test_resume_continues_from_the_last_step(run, tmp_path):
    """Resumed in a copy of the run's folder: the shared run stays as its fixture wrote it
    (resumed in place, it made the tests after this one, in a random order, read step 6)."""
    import shutil

    args, out, _ = run
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    more = train_renderer(replace(args, out=str(copy), steps=6, resume=True))
    assert more["step"] == 6
    assert [h["step"] for h in more["history"]] == [6]  # steps 5..6, validated at 6
    assert load_checkpoint(copy / "last.pt").step == 6
    assert load_checkpoint(out / "last.pt").step == 4


def test_resume_reaches_the_parameters_of_an_uninterrupted_run(run, tmp_path):
    """Issue 13: a resume that re-created the model and optimizer (or left the sampler's
    stream at its seed) still continued from the saved step with a plausible history, which
    was all the test above checked. Six steps in one go and three plus three resumed must
    end on the same weights, optimizer moments and sampler stream."""
    args, _, _ = run
    whole = replace(args, out=str(tmp_path / "whole"), steps=6)
    cut = replace(args, out=str(tmp_path / "cut"), steps=3)
    train_renderer(whole)
    train_renderer(cut)
    train_renderer(replace(cut, steps=6, resume=True))
    a, b = (load_checkpoint(tmp_path / d / "last.pt") for d in ("whole", "cut"))
    assert a.step == b.step == 6
    wa, wb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    moments = list(zip(a.optimizer_state["state"].values(), b.optimizer_state["state"].values(),
                       strict=True))
    assert moments and all(torch.equal(s["exp_avg"], t["exp_avg"]) and
                           torch.equal(s["exp_avg_sq"], t["exp_avg_sq"]) for s, t in moments)
    assert str(a.extra["sampler"]) == str(b.extra["sampler"])


def test_sampler_state_round_trips_the_batch_stream(tiny_data):
    """``ContextSampler.state`` / ``load_state``: a sampler loaded with another's state draws
    the batches that one draws next, and a fresh one does not."""
    from activerir.training.sampler import ContextSampler

    def make() -> ContextSampler:
        return ContextSampler(tiny_data["train"], max_context=5, queries=8, seed=11)

    first = make()
    first.sample(3)
    state = first.state()
    want = [first.sample(2) for _ in range(2)]
    other, fresh = make(), make()
    other.load_state(state)
    got = [other.sample(2) for _ in range(2)]
    for w, g in zip(want, got, strict=True):
        assert w.keys() == g.keys() and all(torch.equal(w[k], g[k]) for k in w)
    assert not torch.equal(fresh.sample(2)["q_src"], want[0]["q_src"])


def test_init_from_starts_a_new_run_from_another_runs_weights(run, tmp_path):
    args, out, _ = run
    warm = replace(args, out=str(tmp_path / "warm"), steps=2, init_from=str(out / "best.pt"))
    res = train_renderer(replace(warm, lr=0.0))  # lr 0: the weights stay the checkpoint's
    assert res["step"] == 2  # a new run: its own step count
    a = load_checkpoint(out / "best.pt").model.state_dict()
    b = load_checkpoint(tmp_path / "warm" / "last.pt").model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="preset 'tiny', expected 'cpu'"):
        train_renderer(replace(warm, preset="cpu", out=str(tmp_path / "bad")))


def test_eval_and_publish_give_a_card_with_scores(run, tiny_root, tiny_data, tmp_path, capsys):
    _, out, _ = run
    report = tmp_path / "eval.json"
    rc = main(["eval-renderer", "--model", str(out / "best.pt"), "--compare", "nearest",
               "--split", "test", "--profile", "tiny", "--root", str(tiny_root),
               "--context-sizes", "1,5", "--contexts-per-scene", "1", "--json", str(report),
               "--no-waveform-metrics"])
    assert rc == 0
    table = capsys.readouterr().out
    assert "| nearest echo | 5 |" in table and "noise floor" in table
    card = publish(PublishArgs(checkpoint=str(out / "best.pt"), eval_json=str(report),
                               out=str(tmp_path / "w" / "fsrir.pt"), context=5))
    assert set(card["evaluation"]["scores"]) == {"nearest echo", f"FS-RIR ({out.name})"}
    assert (tmp_path / "w" / "fsrir.card.md").read_text().startswith("# fsrir.pt")
    assert load_checkpoint(tmp_path / "w" / "fsrir.pt").model.config.preset == "tiny"
    with pytest.raises(ValueError, match="no context size 20"):
        publish(PublishArgs(checkpoint=str(out / "best.pt"), eval_json=str(report),
                            out=str(tmp_path / "w2" / "x.pt"), context=20))
    # --half: a smaller file of the matrices rounded to float16, loading as float32, which
    # predicts as the full file does to about float16's precision
    half = publish(PublishArgs(checkpoint=str(out / "best.pt"), eval_json=str(report),
                               out=str(tmp_path / "w" / "half.pt"), context=5, half=True))
    assert half["half_precision_matrices"] and half["bytes"] < 0.75 * card["bytes"]
    full_m, half_m = (load_checkpoint(tmp_path / "w" / n).model for n in ("fsrir.pt", "half.pt"))
    assert all(p.dtype == torch.float32 for p in half_m.parameters())
    d = tiny_data["test"][0]
    ctx = context_from_indices(d, np.arange(5))
    q = eval_queries(d)
    a, b = (FSRIRModel(m).predict(ctx, q) for m in (full_m, half_m))
    assert not np.array_equal(a, b) and np.abs(a - b).mean() < 2e-3 * np.abs(a).mean()


def test_unknown_model_is_refused_with_the_choices(tiny_root):
    with pytest.raises(SystemExit, match="nearest, mean"):
        main(["eval-renderer", "--model", "no-such.pt", "--profile", "tiny",
              "--root", str(tiny_root), "--split", "test"])


def test_noise_floor_covers_every_metric(tiny_data):
    from activerir.evaluation.renderer_eval import noise_floor, noise_floor_metrics

    d = tiny_data["test"][0]
    fm = noise_floor_metrics(d)
    assert set(fm) == {"stft_l1", "rt60_error_s", "drr_error_db", "c50_error_db"}
    # the second render scored as a prediction against the low-noise ground truth: closer to
    # it than to another single render (the noise floor)
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.data.contexts import eval_targets

    second = stft_mag(d.noise_wave.astype(np.float32), d.spec_profile).numpy()
    assert fm["stft_l1"] == pytest.approx(float(np.abs(second - eval_targets(d)).mean()),
                                          rel=1e-5)
    assert 0 < fm["stft_l1"] < noise_floor(d)
    assert 0 < fm["drr_error_db"] < 20 and 0 < fm["c50_error_db"] < 20


def test_waveform_metrics_score_against_the_low_noise_ground_truth(tiny_data):
    """Predicting the low-noise ground truth's magnitude exactly gives zero RT60, DRR and C50
    error (both waveforms take the stored render's phase); predicting the single render's own
    magnitude, which a noisy-waveform metric would call perfect, does not."""
    from activerir.acoustics.spectrogram import stft_mag
    from activerir.data.contexts import eval_targets
    from activerir.evaluation.renderer_eval import score

    d = tiny_data["test"][0]
    exact = score(eval_targets(d), d)
    for k in ("stft_l1", "drr_error_db", "c50_error_db"):
        assert np.nanmax(exact[k]) < 1e-3, k
    assert np.nanmax(exact["rt60_error_s"]) < 1e-3
    single = score(stft_mag(d.eval_wave.astype(np.float32), d.spec_profile).numpy(), d)
    assert np.nanmean(single["drr_error_db"]) > 0.05


def test_basis_decoder_starts_from_the_principal_components_of_its_examples():
    from activerir.models.fsrir import BasisDecoder, FSRIRConfig

    cfg = FSRIRConfig.preset_config("tiny-lite")
    dec = BasisDecoder(cfg)
    gen = torch.Generator().manual_seed(0)
    n = int(np.prod(cfg.spec_shape))
    # examples in a subspace of fewer dimensions than the basis: reconstructed exactly
    y = -6 + torch.randn(200, 5, generator=gen) @ torch.randn(5, n, generator=gen)
    coef = dec.init_from_outputs(y.view(200, *cfg.spec_shape))
    assert coef.shape == (200, cfg.dec_basis)
    rec = dec.mean + coef @ dec.basis
    assert torch.allclose(rec, y, atol=1e-3)
    assert abs(float(coef[:, 0].std()) - 1.0) < 0.05  # unit coefficients are typical
    with pytest.raises(ValueError, match="at least R"):
        dec.init_from_outputs(y[:3].view(3, *cfg.spec_shape))


def test_lite_config_checks_its_pooling():
    from activerir.models.fsrir import FSRIRConfig

    with pytest.raises(ValueError, match="visual_pool must divide image_size"):
        FSRIRConfig.preset_config("cpu-lite", visual_pool=3)
    with pytest.raises(ValueError, match="dec_basis"):
        FSRIRConfig.preset_config("cpu", dec_basis=-1)


def test_distilled_student_imitates_its_teacher(run, tiny_root, tmp_path, tiny_data):
    from activerir.data.contexts import context_from_indices, eval_queries, random_context_indices
    from activerir.models.fsrir import FSRIR, FSRIRConfig
    from activerir.training.distill import DistillRendererArgs, distill_renderer

    _, out, _ = run
    args = DistillRendererArgs(teacher=str(out / "best.pt"), preset="tiny-lite",
                               data_profile="tiny", root=str(tiny_root), out=str(tmp_path / "d"),
                               decoder_batches=6, decoder_steps=300, encoder_steps=60, batch=2,
                               max_context=5, progress=False)
    res = distill_renderer(args)
    teacher = load_checkpoint(out / "best.pt").model
    student = load_checkpoint(tmp_path / "d" / "distilled.pt").model
    assert student.config.preset == "tiny-lite" and student.config.echo_pool == 2
    assert all(k.startswith("spec_decoder.") for k in res["learned"])
    # the shared parts are the teacher's own tensors
    t_sd = teacher.state_dict()
    assert torch.equal(student.state_dict()["encoder.layers.0.linear1.weight"],
                       t_sd["encoder.layers.0.linear1.weight"])
    # closer to the teacher's predictions than the same student before distillation
    fresh = FSRIR(FSRIRConfig.preset_config("tiny-lite"))
    d = tiny_data["test"][0]
    ctx = context_from_indices(d, random_context_indices(d, 4, 0, 0, 0))
    want = np.log(teacher.predict(ctx, eval_queries(d)))
    got = np.log(student.predict(ctx, eval_queries(d)))
    before = np.log(fresh.predict(ctx, eval_queries(d)))
    assert np.abs(got - want).mean() < 0.5 * np.abs(before - want).mean()
    # a teacher of another architecture cannot give the shared tensors
    with pytest.raises(ValueError, match="cannot give the student"):
        distill_renderer(DistillRendererArgs(teacher=str(out / "best.pt"), preset="cpu-lite",
                                             data_profile="tiny", root=str(tiny_root),
                                             out=str(tmp_path / "bad"), progress=False))
    with pytest.raises(ValueError, match="convolutional decoder"):
        distill_renderer(replace(args, preset="tiny", out=str(tmp_path / "bad2")))


def test_only_rank_zero_prints_the_result_line(monkeypatch, capsys):
    """Under torchrun every rank returns a result, but only rank 0 validates: rank 1's line
    reported an infinite best validation after rank 0's, as the output's last line."""
    from activerir.training.runloop import print_result

    result = {"update": 3, "best_val_final_error": 0.004, "history": [{"update": 1}]}
    monkeypatch.setenv("RANK", "1")
    assert not print_result({**result, "best_val_final_error": float("inf")})
    assert capsys.readouterr().out == ""
    monkeypatch.setenv("RANK", "0")
    assert print_result(result)
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(x) for x in lines] == [{"update": 3, "best_val_final_error": 0.004}]
    monkeypatch.delenv("RANK")  # a plain launch prints too
    assert print_result(result)
