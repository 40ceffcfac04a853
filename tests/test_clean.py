"""The low-noise ground truth: independent renders of the real engine, averaged, with an honest
estimate of its own remaining noise; and a dataset of the previous format is refused."""

from __future__ import annotations

import numpy as np
import pytest

from activerir.acoustics.clean import clean_magnitudes
from activerir.acoustics.engine import AcousticSimulator, EngineConfig
from activerir.acoustics.spectrogram import stft_mag
from activerir.scenes.scene import shoebox

# a reverberant room: its tail's render-to-render scatter is what the mean has to remove
SRC = np.array([[1.5, 1.5], [4.0, 3.0], [2.0, 4.0], [5.5, 1.0]])
RCV = np.array([[5.0, 3.5, 0.0], [1.0, 1.0, np.pi / 2], [5.0, 1.5, np.pi], [2.0, 3.5, 0.0]])


@pytest.fixture(scope="module")
def sim() -> AcousticSimulator:
    return AcousticSimulator(shoebox((7, 5, 3), floor="tile_floor", wall="plaster"),
                             EngineConfig(indirect_rays=100, threads=1, length=4000))


def test_successive_renders_differ_and_the_mean_gets_closer_to_the_expectation(sim) -> None:
    def render() -> np.ndarray:
        return sim.render(SRC, RCV)

    first, second = render(), render()
    assert np.abs(first - second).max() > 1e-4  # independent Monte-Carlo draws
    # a reference from many further renders of the same simulator
    reference = clean_magnitudes(render, 24, "cpu").mean
    two = clean_magnitudes(render, 2, "cpu")
    eight = clean_magnitudes(render, 8, "cpu")
    err = {r: float(np.abs(c.mean - reference).mean()) for r, c in ((2, two), (8, eight))}
    single = float(np.abs(stft_mag(first, "cpu").numpy() - reference).mean())
    assert err[8] < err[2] < single, (err, single)
    # the half-split estimate of the remaining noise shrinks with R, roughly as 1 / sqrt(R)
    res2, res8 = float(two.residual().mean()), float(eight.residual().mean())
    assert res8 < 0.75 * res2, (res2, res8)
    assert two.mean.shape == (len(SRC), 2, 128, 65)


def test_clean_magnitudes_rejects_an_odd_or_tiny_render_count() -> None:
    for bad in (0, 1, 3, 2.0, True):
        with pytest.raises(ValueError, match="even integer"):
            clean_magnitudes(lambda: np.zeros((1, 2, 4000), np.float32), bad, "cpu")


def test_tiny_dataset_carries_the_low_noise_ground_truth(tiny_data) -> None:
    from activerir.data.contexts import eval_targets, single_render_targets
    from activerir.data.profiles import get_data_profile

    d = tiny_data["test"][0]
    clean = d.eval_clean
    assert clean.renders == get_data_profile("tiny").clean_renders == d.meta["clean_renders"]
    gt, one = eval_targets(d), single_render_targets(d)
    assert gt.shape == one.shape == (len(d.eval_src), *d.profile.shape)
    # the ground truth is not the stored single render, and its own noise is below one
    # render's distance from it
    single_err = float(np.abs(one - gt).mean())
    assert single_err > 0
    assert float(clean.residual().mean()) < single_err


def test_a_dataset_of_the_previous_format_says_rebuild(tiny_root, tmp_path) -> None:
    import shutil

    from activerir.data.build import load_split, split_dir
    from activerir.io import StaleFileError, load_archive, save_archive

    root = tmp_path / "data"
    shutil.copytree(tiny_root / "tiny" / "test", root / "tiny" / "test")
    path = next(split_dir(root, "tiny", "test").glob("*.npz"))
    from activerir.data.scene_data import DATA_FORMAT_VERSION, DATA_KIND

    arrays, header = load_archive(path, kind=DATA_KIND, version=DATA_FORMAT_VERSION)
    for k in ("eval_mag_a", "eval_mag_b"):  # a version-1 file had no low-noise ground truth
        arrays.pop(k)
    save_archive(path, arrays, header["meta"], kind=DATA_KIND, version=1,
                 cfg_hash=header["config_hash"], compress=False)
    with pytest.raises(StaleFileError, match="format version 1.*rebuild.*build-data"):
        load_split("test", "tiny", root)
