"""Issue 11: from an exploration to an acoustic model a user can query and listen to.

On the tiny test scene, with the committed policy and the committed FS-RIR (through
``default``, never its numbers): ``explore`` saves a versioned context file and a picture,
``render`` writes a 2-channel 16 kHz RIR and an auralized file of length len(dry) + len(rir)
- 1 that does not clip, the Griffin-Lim waveform loses little against the predicted
magnitude, the predicted energy map follows the engine's, and each bad input is refused.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

import activerir
from activerir.acoustics.audio import dry_test_signal, read_dry
from activerir.acoustics.phase import griffin_lim, spectral_convergence
from activerir.acoustics.spectrogram import SAMPLE_RATE, stft_mag
from activerir.cli import main
from activerir.io import StaleFileError, load_archive, save_archive
from activerir.models.pretrained import DEFAULT_POLICY
from activerir.product.context_file import CONTEXT_FORMAT_VERSION, CONTEXT_KIND, ExploredContext
from activerir.product.context_file import renderer_hash as context_hash

SCENE = "tiny-test-000-apartment"


def run(args: list[str]) -> int:
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def explored(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The committed policy's context on the tiny test scene (T = 60, N = 10, seed 0)."""
    out = tmp_path_factory.mktemp("explore") / "room.acx"
    assert run(["explore", "--scene", SCENE, "--agent", DEFAULT_POLICY, "--root", tiny_root,
                "--profile", "tiny", "--time-budget", 60, "--sample-budget", 10,
                "--out", out]) == 0
    return out


@pytest.fixture(scope="module")
def explored_full(tiny_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The committed policy's context with the paper's budgets (T = 200, N = 20, seed 0)."""
    out = tmp_path_factory.mktemp("explore-full") / "room.acx"
    assert run(["explore", "--scene", SCENE, "--agent", DEFAULT_POLICY, "--root", tiny_root,
                "--profile", "tiny", "--out", out]) == 0
    return out


@pytest.fixture(scope="module")
def room(explored: Path):
    return activerir.load_context(explored)


@pytest.fixture(scope="module")
def dry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("dry") / "dry.wav"
    assert run(["test-signal", "--out", out]) == 0
    return out


def pair(tiny_data) -> tuple[np.ndarray, np.ndarray]:
    nodes = tiny_data["test"][0].nodes
    far = int(np.argmax(np.linalg.norm(nodes - nodes[0], axis=1)))
    return nodes[0], nodes[far]


# ----------------------------------------------------------------------------- explore
def test_explore_saves_a_versioned_context_of_the_policy_and_a_picture(explored: Path,
                                                                        tiny_data) -> None:
    arrays, header = load_archive(explored, kind=CONTEXT_KIND, version=CONTEXT_FORMAT_VERSION)
    meta = header["meta"]
    d = tiny_data["test"][0]
    assert meta["scene"] == {"ref": SCENE, "name": SCENE, "digest": d.meta["scene_digest"],
                             "source": "dataset"}
    assert meta["agent"] == "policy-cpu" and meta["renderer"]["spec"] == "default"
    assert meta["time_budget"] == 60 and len(arrays["trajectory"]) == 61
    c = len(arrays["poses"])
    assert 1 <= c <= 10
    assert arrays["echo_mag"].shape == (c, 2, 128, 65) and arrays["rgb"].shape[0] == c
    # every sample was taken on the scene's graph, and its echo is the dataset's echo there
    for pose, mag in zip(arrays["poses"], arrays["echo_mag"], strict=True):
        node = d.node_at(pose[:2])
        k = int(round(pose[2] / (np.pi / 2))) % 4
        want = stft_mag(d.echo[node, k].astype(np.float32), d.spec_profile).numpy()
        np.testing.assert_allclose(mag, want, rtol=1e-4, atol=1e-6)
    assert 0 < meta["eval_stft_l1"] < 1
    png = explored.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_seeded_explorations_agree(tiny_root: Path, tmp_path: Path) -> None:
    paths = [tmp_path / f"r{i}.acx" for i in range(2)]
    for p in paths:
        assert run(["explore", "--scene", SCENE, "--agent", "uniform", "--root", tiny_root,
                    "--time-budget", 24, "--sample-budget", 4, "--seed", 3, "--out", p]) == 0
    a, b = (ExploredContext.load(p) for p in paths)
    np.testing.assert_array_equal(a.context.poses, b.context.poses)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_unbuilt_scene_is_explored_from_its_mesh(tiny_root: Path, tmp_path: Path) -> None:
    """A scene outside every built dataset (here the tiny test flat exported as a mesh) gets
    its views and echoes rendered on the spot; its context has no evaluation error."""
    from activerir.scenes.resolve import resolve_scene

    mesh = resolve_scene(SCENE, tiny=True).export_mesh(tmp_path / "flat.obj")
    out = tmp_path / "mesh.acx"
    assert run(["explore", "--scene", mesh, "--agent", "frontier", "--root", tiny_root,
                "--time-budget", 16, "--sample-budget", 3, "--out", out]) == 0
    e = ExploredContext.load(out)
    assert e.meta["scene"]["source"] == "built on the spot"
    assert e.meta["scene"]["ref"] == str(Path(mesh).resolve())
    assert e.meta["eval_stft_l1"] is None and 1 <= len(e.context) <= 3
    assert np.isfinite(e.context.echo_mag).all() and e.context.echo_mag.max() > 0


# ----------------------------------------------------------------------------- acceptance 1
def test_render_writes_a_binaural_16k_rir_and_an_unclipped_auralization(
        explored: Path, dry: Path, tiny_data, tmp_path: Path) -> None:
    src, rcv = pair(tiny_data)
    rir, wet = tmp_path / "rir.wav", tmp_path / "wet.wav"
    assert run(["render", "--context", explored, f"--source={src[0]},{src[1]}",
                f"--receiver={rcv[0]},{rcv[1]},90", "--out", rir, "--audio", dry,
                "--out-audio", wet]) == 0
    rate, h = wavfile.read(rir)
    assert rate == SAMPLE_RATE and h.ndim == 2 and h.shape[1] == 2
    assert np.isfinite(h).all() and np.sqrt((h**2).mean(axis=0)).min() > 1e-6  # both ears
    rate_d, x = wavfile.read(dry)
    rate_w, y = wavfile.read(wet)
    assert rate_w == rate_d == SAMPLE_RATE and y.shape == (len(x) + len(h) - 1, 2)
    assert np.isfinite(y).all() and 0.5 < np.abs(y).max() < 1.0


def test_a_dry_file_of_another_rate_and_stereo_is_resampled_and_mixed(
        room, tiny_data, tmp_path: Path) -> None:
    src, rcv = pair(tiny_data)
    def tone(rate: int) -> np.ndarray:  # 1.5 s of 200 Hz + 3 kHz at ``rate``
        t = np.arange(int(1.5 * rate)) / rate
        return 0.6 * np.sin(2 * np.pi * 200 * t) + 0.3 * np.sin(2 * np.pi * 3000 * t)

    at_44k, mono = tone(44_100), tone(SAMPLE_RATE)
    stereo = (np.stack([at_44k, 0.5 * at_44k], axis=1) * 32767).astype(np.int16)
    wavfile.write(tmp_path / "dry44.wav", 44_100, stereo)
    x, conv = read_dry(tmp_path / "dry44.wav")
    assert conv == {"rate_in": 44_100, "channels_in": 2, "resampled": True, "mixed": True}
    assert len(x) == 24_000  # 1.5 s at 16 kHz
    np.testing.assert_allclose(x[1000:23000], 0.75 * mono[1000:23000], atol=0.02)
    out = room.render_wav(src, (*rcv, 0.0), tmp_path / "r.wav", tmp_path / "dry44.wav",
                          tmp_path / "w.wav")
    assert out["wet_samples"] == len(x) + out["rir_samples"] - 1
    _, y = wavfile.read(tmp_path / "w.wav")
    assert y.shape == (out["wet_samples"], 2) and np.abs(y).max() < 1.0


# ----------------------------------------------------------------------------- acceptance 2
def test_griffin_lim_waveform_loses_little_against_the_predicted_magnitude(room,
                                                                            tiny_data) -> None:
    from activerir.data.contexts import eval_targets

    d = tiny_data["test"][0]
    k = 16
    gt = eval_targets(d)[:k]
    pred = room.predict(d.eval_src[:k], d.eval_rcv[:k], waveforms=True)
    assert pred.waveform is not None and pred.waveform.shape == (k, 2, 8000)
    base = np.abs(pred.magnitude - gt).mean()
    after = np.abs(stft_mag(pred.waveform, d.spec_profile).numpy() - gt).mean()
    assert after <= 1.2 * base, (after, base)


def test_griffin_lim_recovers_a_real_rir_from_its_magnitude_reproducibly(tiny_data) -> None:
    d = tiny_data["test"][0]
    wave = d.eval_wave[:4].astype(np.float32)
    mag = stft_mag(wave, d.spec_profile).numpy()
    rec = griffin_lim(mag, d.spec_profile, n_iter=60)
    assert spectral_convergence(rec, mag) < 0.15
    assert spectral_convergence(griffin_lim(mag, n_iter=0), mag) > 2 * spectral_convergence(
        rec, mag)  # the iterations are what makes it consistent
    np.testing.assert_array_equal(rec, griffin_lim(mag, d.spec_profile, n_iter=60))


# ----------------------------------------------------------------------------- acceptance 3
def test_predicted_energy_map_follows_the_engines(explored_full: Path, tmp_path: Path) -> None:
    out = tmp_path / "map.png"
    assert run(["acoustic-map", "--context", explored_full, "--source=3.5,1.5", "--metric",
                "energy", "--renders", 4, "--every-source", "--out", out]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(out.with_suffix(".json").read_text())
    # The engine's maps are Monte-Carlo draws: seeded here (one engine thread, a new context
    # per map: conftest), and the bounds set from their spread, 22 maps of independent draws
    # (same context, one thread): r 0.80 to 0.85 for this source (bound 0.6, 0.2 below the
    # lowest); the distance correlations -0.96 to -0.92 for the engine's (bound -0.5).
    assert summary["nodes"] == 19 and summary["pearson_r"] > 0.6, summary
    pred, eng = np.array(summary["predicted"]), np.array(summary["engine"])
    # energy falls with distance from the source in both maps
    d = np.linalg.norm(np.array(summary["node_xy"]) - [3.5, 1.5], axis=1)
    assert np.corrcoef(d, pred)[0, 1] < -0.5 and np.corrcoef(d, eng)[0, 1] < -0.5
    # Acceptance 3, over every node of the graph as the source: a single map's r is too close to
    # 0.9 for some sources to bound each one, so the bounds are on the median map and on three
    # quarters of the maps at 0.85. Measured with level-cpu v5 over 6 independent draws of all
    # 19 maps (two engine threads, `scripts/map_spread.py --every-source`): median 0.958 to
    # 0.967, every map at 0.863 or more (v4: median 0.954 to 0.968, every map at
    # 0.851 or more; v3:
    # median 0.945 to 0.960, 95 to 100% of the maps at 0.85 or more, every map at 0.823 or
    # more; v2, 8 draws: median 0.947 to 0.959; v1, 22 draws: median 0.886 to 0.909, every map
    # at 0.75 or more).
    every = summary["every_source"]
    assert every["sources"] == every["scored"] == 19, every
    assert every["median"] >= 0.9, every
    assert np.mean(np.array(every["r"]) >= 0.85) >= 0.75, every


def test_the_demos_energy_map_follows_the_engine_within_6_db(room) -> None:
    """``make demo``'s map (this context: the committed policy's 10 samples; the source at the
    node nearest the samples' centre). Over 30 independent draws (two engine threads) with
    level-cpu v5 (`scripts/map_spread.py --draws 30`): Pearson r 0.901 to 0.957 (median 0.938)
    and the worst node 4.39 to 5.15 dB off, so both bounds hold on every draw measured; with
    level-cpu v4 (two runs of 20) r 0.872 to 0.952 and 4.36 to 6.29 dB,
    inside the spread; level-cpu v3 in the same run r 0.876 to 0.941 and 4.85 to 6.76 dB,
    level-cpu v2 (earlier) r 0.916 to 0.964 and 4.83 to 5.07 dB (level-cpu v1: r 0.91, and about
    17 dB low in the room sampled twice with the FS-RIR alone)."""
    from activerir.product.acoustic_map import compute_map

    centre = room.context.poses[:, :2].mean(axis=0)
    source = room.nodes[int(np.argmin(np.linalg.norm(room.nodes - centre, axis=1)))]
    summary = compute_map(room, source, "energy").summary()
    assert summary["pearson_r"] >= 0.9, summary
    assert summary["max_abs_error"] <= 6.0, summary


def test_waveform_metric_map_is_finite_where_measurable(room) -> None:
    from activerir.product.acoustic_map import compute_map

    amap = compute_map(room, (2.5, 2.5), "c50", engine=False)
    assert amap.engine is None and amap.pearson_r is None
    assert np.isfinite(amap.predicted).mean() > 0.9 and np.nanmax(amap.predicted) < 100


# ----------------------------------------------------------------------------- Python API
def test_predict_is_batched_and_matches_single_queries(room, tiny_data) -> None:
    d = tiny_data["test"][0]
    src, rcv = d.eval_src[:3], d.eval_rcv[:3]
    batch = room.predict(src, rcv, waveforms=False)
    assert batch.magnitude.shape == (3, 2, 128, 65) and batch.waveform is None
    for i in range(3):
        one = room.predict(src[i], rcv[i], waveforms=False).magnitude[0]
        np.testing.assert_allclose(batch.magnitude[i], one, rtol=1e-4, atol=1e-7)


# ----------------------------------------------------------------------------- bad input
def _resave(src: Path, dst: Path, version: int = CONTEXT_FORMAT_VERSION, **meta_changes) -> Path:
    arrays, header = load_archive(src, kind=CONTEXT_KIND, version=CONTEXT_FORMAT_VERSION)
    meta = header["meta"]
    for key, value in meta_changes.items():
        meta["renderer"][key] = value
    save_archive(dst, arrays, meta, kind=CONTEXT_KIND, version=version,
                 cfg_hash=context_hash(meta))
    return dst


def render_error(args: list) -> str:
    with pytest.raises(SystemExit) as info:
        run(["render", *args])
    msg = str(info.value.code)
    assert msg.startswith("activerir render: error:"), msg
    return msg


def test_context_of_another_format_version_or_corrupt_is_refused(explored: Path,
                                                                 tmp_path: Path) -> None:
    old = _resave(explored, tmp_path / "v2.acx", version=CONTEXT_FORMAT_VERSION + 1)
    with pytest.raises(StaleFileError, match="format version 2, expected 1"):
        activerir.load_context(old)
    bad = tmp_path / "bad.acx"
    bad.write_bytes(b"not a zip file at all")
    msg = render_error(["--context", bad, "--source=0.5,1.5", "--receiver=4.5,2.5,0",
                        "--out", tmp_path / "x.wav"])
    assert "corrupt" in msg and not (tmp_path / "x.wav").exists()


def test_context_of_another_renderer_is_refused(explored: Path, tmp_path: Path) -> None:
    changed = _resave(explored, tmp_path / "w.acx", digest="0123456789abcdef")
    with pytest.raises(ValueError, match="weights 0123456789abcdef.*pass the renderer"):
        activerir.load_context(changed)
    activerir.load_context(changed, renderer="default")  # an explicit choice is honoured
    paper = _resave(explored, tmp_path / "p.acx", spec_profile="paper")
    with pytest.raises(ValueError, match="inconsistent|spectrogram profile"):
        activerir.load_context(paper)
    msg = render_error(["--context", explored, "--renderer", tmp_path / "none.pt",
                        "--source=0.5,1.5", "--receiver=4.5,2.5,0", "--out", tmp_path / "x.wav"])
    assert "no such renderer" in msg and "none.pt" in msg


def test_queries_outside_the_scene_or_inside_an_object_are_refused(room, explored: Path,
                                                                   tmp_path: Path) -> None:
    scene = room.scene
    box = max(scene.furniture, key=lambda b: (b.hi[0] - b.lo[0]) * (b.hi[1] - b.lo[1])
              if b.hi[2] > 0.4 else 0.0)
    inside = (0.5 * (box.lo[0] + box.hi[0]), 0.5 * (box.lo[1] + box.hi[1]))
    with pytest.raises(ValueError, match=r"query 0: receiver .* (inside|not above a floor)"):
        room.predict([[2.5, 2.5]], [[inside[0], inside[1], 0.0]])
    with pytest.raises(ValueError, match=r"query 1: source .* outside the scene bounds"):
        room.predict([[2.5, 2.5], [40.0, 2.5]], [[1.5, 1.5, 0.0], [1.5, 1.5, 0.0]])
    with pytest.raises(ValueError, match="NaN"):
        room.predict([[np.nan, 2.5]], [[1.5, 1.5, 0.0]])
    out = tmp_path / "x.wav"
    msg = render_error(["--context", explored, "--source=-30,1", "--receiver=1.5,1.5,0",
                        "--out", out])
    assert "outside the scene bounds" in msg and not out.exists()
    with pytest.raises(SystemExit, match="outside the scene bounds"):
        run(["acoustic-map", "--context", explored, "--source=99,99", "--out", tmp_path / "m.png"])
    with pytest.raises(SystemExit, match="--metric 'loudness': expected one of energy"):
        run(["acoustic-map", "--context", explored, "--source=2.5,2.5", "--metric", "loudness",
             "--out", tmp_path / "m.png"])
    with pytest.raises(SystemExit, match="cannot go with --no-engine"):
        run(["acoustic-map", "--context", explored, "--source=2.5,2.5", "--no-engine",
             "--every-source", "--out", tmp_path / "m.png"])
    assert not (tmp_path / "m.png").exists()


@pytest.mark.parametrize(("kind", "match"), [
    ("text", "is not a WAV file"), ("empty", "has no samples"),
    ("channels", "has 3 channels; expected mono or stereo"), ("missing", "no such file")])
def test_bad_dry_audio_is_refused_and_nothing_is_written(explored: Path, tmp_path: Path,
                                                         kind: str, match: str) -> None:
    dry = tmp_path / "dry.wav"
    if kind == "text":
        dry.write_text("this is not audio\n")
    elif kind == "empty":
        wavfile.write(dry, SAMPLE_RATE, np.zeros(0, np.int16))
    elif kind == "channels":
        wavfile.write(dry, SAMPLE_RATE, np.zeros((1600, 3), np.int16))
    rir, wet = tmp_path / "rir.wav", tmp_path / "wet.wav"
    msg = render_error(["--context", explored, "--source=0.5,1.5", "--receiver=4.5,2.5,0",
                        "--out", rir, "--audio", dry, "--out-audio", wet])
    assert re.search(match, msg), msg
    assert not rir.exists() and not wet.exists()


def test_audio_without_an_output_is_refused(explored: Path, dry: Path, tmp_path: Path) -> None:
    msg = render_error(["--context", explored, "--source=0.5,1.5", "--receiver=4.5,2.5,0",
                        "--out", tmp_path / "r.wav", "--audio", dry])
    assert "--audio needs --out-audio" in msg


# ----------------------------------------------------------------------------- test signal
def test_dry_test_signal_is_deterministic_broadband_and_unclipped(dry: Path) -> None:
    rate, x = wavfile.read(dry)
    assert rate == SAMPLE_RATE and x.shape == (2 * SAMPLE_RATE,) and x.dtype == np.float32
    np.testing.assert_array_equal(x, dry_test_signal())
    assert 0.5 < np.abs(x).max() < 1.0
    spec = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), 1 / SAMPLE_RATE)
    bands = [spec[(f >= lo) & (f < hi)].sum() for lo, hi in ((100, 500), (500, 2000),
                                                             (2000, 7000))]
    assert min(bands) > 1e-3 * max(bands)  # the sweep covers low, mid and high bands


def test_regression_test_signal_of_infinite_length_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``test-signal --seconds=1e400`` (inf) reached ``int(round(inf))`` in the signal maker and
    ended in an OverflowError traceback (found by the CLI fuzzer); lengths are now bounded, and
    a number that is not finite is refused where every command's options are parsed."""
    for bad in ("1e400", "nan"):  # argparse's error: exit status 2, the value named
        out = tmp_path / f"dry-{bad}.wav"
        with pytest.raises(SystemExit) as exc:
            run(["test-signal", f"--seconds={bad}", "--out", out])
        assert exc.value.code == 2 and not out.exists()
        assert "argument --seconds: expected a finite number" in capsys.readouterr().err
    for bad in ("1", "601"):
        out = tmp_path / f"dry-{bad}.wav"
        with pytest.raises(SystemExit) as exc:
            run(["test-signal", f"--seconds={bad}", "--out", out])
        # a message (SystemExit(str): exit status 1), never a traceback
        assert "1.5 to 600 s" in str(exc.value.code) and not out.exists()
