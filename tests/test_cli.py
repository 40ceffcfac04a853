"""Acceptance 6: ``activerir rir`` writes a 2-channel 16 kHz WAV (left ear first) and
``activerir show-scene`` a PNG; bad input ends with a clear message and a nonzero exit."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.io import wavfile

from activerir.acoustics.metrics import direct_peak
from activerir.cli import main
from activerir.scenes.navgrid import build_navgrid
from activerir.scenes.resolve import resolve_scene

SCENE = "tiny-train-000-apartment"


@pytest.fixture(scope="module")
def clear_pair() -> tuple[np.ndarray, np.ndarray]:
    """Two navigation nodes about 3 m apart that see each other at ear height (near enough
    that the direct sound stands out of the reflections)."""
    scene = resolve_scene(SCENE, tiny=True)
    nodes = build_navgrid(scene).nodes
    pairs = sorted(itertools.combinations(range(len(nodes)), 2),
                   key=lambda ab: abs(np.linalg.norm(nodes[ab[0]] - nodes[ab[1]]) - 3.0))
    for a, b in pairs:
        p, q = np.r_[nodes[a], 1.5], np.r_[nodes[b], 1.5]
        hit, _, _ = scene.mesh.ray.intersects_location([p], [(q - p) / np.linalg.norm(q - p)],
                                                       multiple_hits=False)
        if not len(hit) or np.linalg.norm(hit[0] - p) > np.linalg.norm(q - p):
            return nodes[a], nodes[b]
    raise AssertionError(f"no two nodes of {SCENE} see each other")


def rir(tmp_path: Path, source: tuple[float, float], receiver: tuple[float, float, float],
        name: str = "rir.wav") -> tuple[int, np.ndarray]:
    out = tmp_path / name
    code = main(["rir", "--scene", SCENE, "--profile", "tiny",
                 f"--source={source[0]},{source[1]}",
                 f"--receiver={receiver[0]},{receiver[1]},{receiver[2]}", "--out", str(out)])
    assert code == 0
    return wavfile.read(out)


def test_rir_writes_a_binaural_16_khz_wav_left_ear_first(tmp_path: Path, clear_pair) -> None:
    src, rcv = clear_pair
    to_source = np.degrees(np.arctan2(*(src - rcv)[::-1]))
    # facing so that the source is on the left (heading + 90 deg), then on the right
    rate, left = rir(tmp_path, tuple(src), (*rcv, to_source - 90.0), "left.wav")
    _, right = rir(tmp_path, tuple(src), (*rcv, to_source + 90.0), "right.wav")
    assert rate == 16_000
    assert left.shape == (16_000, 2) and left.dtype == np.float32  # 1 s, channels last
    assert np.isfinite(left).all() and np.abs(left).max() > 0

    def ear_db(w: np.ndarray) -> np.ndarray:  # the direct sound: up to 2 ms after its peak
        peak = direct_peak(np.abs(w).mean(1))
        return 10 * np.log10((w[: peak + 32].astype(np.float64) ** 2).sum(0))

    assert ear_db(left)[0] - ear_db(left)[1] > 3.0  # channel 0 is the left ear
    assert ear_db(right)[1] - ear_db(right)[0] > 3.0


def test_show_scene_writes_a_picture(tmp_path: Path) -> None:
    out = tmp_path / "scene.png"
    assert main(["show-scene", SCENE, "--profile", "tiny", "--views", "3",
                 "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
        pixels = np.asarray(im.convert("RGB"), dtype=np.float64)
    assert w > 800 and h > 400
    assert pixels.std() > 20  # not blank
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500  # a plan and camera views


@pytest.mark.parametrize(("args", "match"), [
    (["--source=-5,-5", "--receiver=1.5,1.5,0"], r"source \(-5\.0, -5\.0\) is outside"),
    # regression (issue 12): a negative value as its own argument was taken for an option
    (["--source", "-0.05,2.5", "--receiver", "1.5,1.5,0"], r"source \(-0\.05, 2\.5\) is"),
    (["--source", "1.5,1.5", "--receiver", "-3,1.5,-90"], r"receiver \(-3\.0, 1\.5\) is outside"),
    (["--source=nan,1.5", "--receiver=1.5,1.5,0"], "source .*nan.* not finite"),
    (["--source=1.5,1.5", "--receiver=3.5,3.5,nan"], "heading nan"),
    (["--source=1.5,1.5", "--receiver=1.5,1.5"], "X,Y,THETA_DEG"),
])
def test_bad_rir_input_is_a_clear_error(tmp_path: Path, args: list[str], match: str) -> None:
    out = tmp_path / "bad.wav"
    with pytest.raises(SystemExit) as info:
        main(["rir", "--scene", SCENE, "--profile", "tiny", "--out", str(out), *args])
    assert info.value.code not in (0, None)
    assert str(info.value.code).startswith("activerir rir: error:")
    assert re.search(match, str(info.value.code)), info.value.code
    assert not out.exists()


def test_pose_off_the_floor_or_in_furniture_is_refused(tmp_path: Path) -> None:
    scene = resolve_scene(SCENE, tiny=True)
    box = max(scene.furniture, key=lambda b: (b.hi[0] - b.lo[0]) * (b.hi[1] - b.lo[1])
              if b.hi[2] > 0.4 else 0.0)
    inside = (0.5 * (box.lo[0] + box.hi[0]), 0.5 * (box.lo[1] + box.hi[1]))
    with pytest.raises(SystemExit, match=r"receiver .* not above a floor in free space"):
        main(["rir", "--scene", SCENE, "--profile", "tiny", "--source=1.5,1.5",
              f"--receiver={inside[0]},{inside[1]},0", "--out", str(tmp_path / "x.wav")])


def test_unknown_scene_lists_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="unknown scene 'nowhere'.*tiny-train-000-apartment"):
        main(["show-scene", "nowhere", "--profile", "tiny", "--out", str(tmp_path / "x.png")])


def test_changed_flags_replay_to_the_same_config() -> None:
    """The command lines written into cards and reports parse back to the config they came
    from: values that differ from the defaults only, booleans as --x / --no-x, empty strings
    and tuples spelled so the shell and argparse take them."""
    import argparse
    import shlex

    from activerir.cliargs import add_dataclass_args, from_args
    from activerir.io import changed_flags
    from activerir.training.policy import TrainPolicyArgs

    cfg = TrainPolicyArgs(preset="fast-guided", imitate="oracle", lr=1e-4, progress=False,
                          resume=True, num_train_scenes=17, out="runs/a b", init_from="")
    flags = changed_flags(cfg, skip=())
    assert "--imitate oracle" in flags and "--no-progress" in flags and "--init-from" not in flags
    assert "--reward " not in flags  # the default is not spelled out
    parser = argparse.ArgumentParser()
    add_dataclass_args(parser, TrainPolicyArgs)
    assert from_args(TrainPolicyArgs, parser.parse_args(shlex.split(flags))) == cfg
    assert changed_flags(TrainPolicyArgs()) == ""


@pytest.mark.parametrize(("argv", "message"), [
    # issue 23: a negative thread count reached torch.set_num_threads (RuntimeError traceback)
    (["distill-renderer", "--threads=-1"], "argument --threads: expected an integer >= 0, got -1"),
    (["build-data", "--workers", "0"], "argument --workers: expected an integer >= 1, got 0"),
    (["eval-headroom", "--context-sizes", "1,0,5"],
     "argument --context-sizes: expected an integer >= 1, got 0"),
    (["train-policy", "--lr", "nan"], "argument --lr: expected a finite number, got nan"),
    (["train-renderer", "--grad-clip=-1"], "argument --grad-clip: expected a number >= 0"),
])
def test_regression_bad_numbers_are_refused_where_options_are_parsed(
        argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and message in err, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(
        f"activerir {argv[0]}: error: argument")


def test_zero_where_it_means_something_and_signed_angles_parse() -> None:
    """0 passes where it is a documented value (threads: torch's default; val-every: only at the
    end); an angle may be negative."""
    import argparse

    from activerir.cliargs import add_dataclass_args
    from activerir.product.cli import AcousticMapArgs
    from activerir.training.policy import TrainPolicyArgs

    for cls, argv, field, value in ((TrainPolicyArgs, ["--threads", "0", "--val-every=0"],
                                     "val_every", 0),
                                    (AcousticMapArgs, ["--context", "c.acx", "--heading=-90"],
                                     "heading", -90.0)):
        parser = argparse.ArgumentParser()
        add_dataclass_args(parser, cls)
        assert getattr(parser.parse_args(argv), field) == value
