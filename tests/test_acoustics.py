"""The acoustic engine wrapper against physics, on tiny shoebox rooms rendered by the real
engine (rlr_audio_propagation)."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from activerir.acoustics import metrics
from activerir.acoustics.bench import bench_engine
from activerir.acoustics.engine import (
    THREADS_VAR,
    AcousticSimulator,
    EngineConfig,
    EngineError,
    _engine_call,
    _EngineOutput,
    heading_quaternions,
    noise_floor,
    validate_material_database,
)
from activerir.acoustics.spectrogram import stft_l1, stft_mag
from activerir.scenes.materials import BANDS_HZ, engine_material_database, get_material
from activerir.scenes.scene import Scene, shoebox

FS = 16_000
C = 343.0
SOFT = {"floor": "carpet", "wall": "brick", "ceiling": "perforated_gypsum"}


@pytest.fixture
def room() -> AcousticSimulator:
    """An 8 x 6 x 3 m room, soft enough that the direct sound stands out. A new simulator per
    test: a new context repeats its draws (one engine thread, conftest), so what a test renders
    does not depend on which tests rendered before it (the suite runs in a random order)."""
    return AcousticSimulator(shoebox((8, 6, 3), **SOFT), EngineConfig(length=4000))


def render_one(sim: AcousticSimulator, src: tuple[float, float],
               rcv: tuple[float, float, float]) -> np.ndarray:
    return sim.render(np.array([src]), np.array([rcv]))[0].astype(np.float64)


def interaural_lag_ms(w: np.ndarray) -> float:
    """How much later the right ear hears the direct sound than the left (ms): the
    cross-correlation lag of the direct part below 1.5 kHz, where the interaural time
    difference is carried (the built-in HRTF aligns the broadband peaks of both ears)."""
    direct = sosfiltfilt(butter(4, 1500, fs=FS, output="sos"), w[:, : int(0.012 * FS)], axis=-1)
    xc = np.correlate(direct[1], direct[0], "full")
    return float((np.argmax(xc) - (direct.shape[1] - 1)) / FS * 1e3)


def direct_energy_db(w: np.ndarray) -> np.ndarray:
    peak = metrics.direct_peak(w.mean(0))
    return 10 * np.log10((w[:, : peak + int(0.003 * FS)] ** 2).sum(-1))


# ---------------------------------------------------------------------------- binaural
def test_source_on_the_left_is_louder_and_earlier_in_channel_0(room: AcousticSimulator) -> None:
    """Acceptance 2: more direct-sound energy and an earlier onset in the left channel.

    The onset difference is the interaural time difference, measured as the lag of the
    low-passed cross-correlation: a threshold crossing is no onset measure with this HRTF
    (its broadband peaks are aligned in both ears, and the shadowed ear's smeared response
    crosses a threshold relative to its own peak earlier)."""
    left = render_one(room, (4.0, 5.0), (4.0, 3.0, 0.0))  # facing +x, source at +y: left
    right = render_one(room, (4.0, 1.0), (4.0, 3.0, 0.0))
    e_left, e_right = direct_energy_db(left), direct_energy_db(right)
    assert e_left[0] - e_left[1] > 4.0
    assert e_right[1] - e_right[0] > 4.0
    # A 90 degree source: the far ear lags by about a head width / c (0.4 to 0.8 ms).
    assert 0.3 < interaural_lag_ms(left) < 0.9
    assert -0.9 < interaural_lag_ms(right) < -0.3
    front = render_one(room, (6.0, 3.0), (4.0, 3.0, 0.0))
    assert abs(np.diff(direct_energy_db(front))[0]) < 1.0
    assert abs(interaural_lag_ms(front)) < 0.1


def test_turning_180_degrees_swaps_the_ears(room: AcousticSimulator) -> None:
    facing = direct_energy_db(render_one(room, (4.0, 5.0), (4.0, 3.0, 0.0)))
    turned_w = render_one(room, (4.0, 5.0), (4.0, 3.0, np.pi))
    turned = direct_energy_db(turned_w)
    assert turned[1] - turned[0] > 4.0
    np.testing.assert_allclose(turned[::-1], facing, atol=1.0)
    assert interaural_lag_ms(turned_w) < -0.3


def test_headings_90_and_270_degrees_put_the_source_on_the_right_then_left(
        room: AcousticSimulator) -> None:
    """Issue 13: a flipped heading sign in ``heading_quaternions`` (theta -> -theta) passed
    the binaural tests, which tried only headings 0 and pi, where the flip changes nothing.
    A source at +x is on the right of a listener facing +y (90 degrees) and on the left of one
    facing -y (270 degrees)."""
    up = render_one(room, (6.0, 3.0), (4.0, 3.0, np.pi / 2))
    down = render_one(room, (6.0, 3.0), (4.0, 3.0, 3 * np.pi / 2))
    e_up, e_down = direct_energy_db(up), direct_energy_db(down)
    assert e_up[1] - e_up[0] > 4.0 and -0.9 < interaural_lag_ms(up) < -0.3
    assert e_down[0] - e_down[1] > 4.0 and 0.3 < interaural_lag_ms(down) < 0.9


def test_heading_quaternions_map_the_listener_frame() -> None:
    theta = np.array([0.0, np.pi / 2, 2.0, -3.0])
    q = heading_quaternions(theta)
    rot = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, :1]]))  # scipy wants x, y, z, w
    forward = rot.apply([0.0, 0.0, -1.0])  # the engine's listener faces -Z (back is +Z)
    np.testing.assert_allclose(forward, np.column_stack(
        [np.cos(theta), np.sin(theta), np.zeros(4)]), atol=1e-12)
    np.testing.assert_allclose(rot.apply([0.0, 1.0, 0.0]), np.tile([0, 0, 1.0], (4, 1)),
                               atol=1e-12)
    left = rot.apply([-1.0, 0.0, 0.0])  # local -right
    np.testing.assert_allclose(left, np.column_stack(
        [-np.sin(theta), np.cos(theta), np.zeros(4)]), atol=1e-12)


# ---------------------------------------------------------------------------- timing
def test_direct_sound_arrives_after_distance_over_c(room: AcousticSimulator) -> None:
    """The direct-path peak of each ear comes distance / 343 m/s after time 0 within 1 ms, and
    the delays grow by exactly 1 / c per metre (what is left is a constant latency of the
    HRTF filter, about 0.75 ms)."""
    distances = np.array([1.0, 2.5, 4.0, 5.5])
    peaks = []
    for d in distances:
        w = render_one(room, (1.5 + d, 3.0), (1.5, 3.0, 0.0))
        peaks.append([metrics.direct_peak(w[ch]) / FS for ch in range(2)])
        peaks[-1].append(metrics.direct_peak(np.abs(w).mean(0)) / FS)
    t = np.array(peaks)  # (distance, left / right / both)
    assert (np.abs(t - distances[:, None] / C) < 1e-3).all(), t - distances[:, None] / C
    slope, latency = np.polyfit(distances, t[:, 2], 1)
    assert slope == pytest.approx(1 / C, rel=0.03)
    assert 0.0 <= latency < 1e-3


# ---------------------------------------------------------------------------- reverberation
def air_attenuation_db_per_m(f: float, temp_c: float = 20.0, humidity: float = 50.0) -> float:
    """Atmospheric absorption (ISO 9613-1) at sea-level pressure, dB per metre."""
    t, t0, t01 = temp_c + 273.15, 293.15, 273.16
    h = humidity * 10 ** (-6.8346 * (t01 / t) ** 1.261 + 4.6151)  # molar water vapour, %
    fr_o = 24 + 4.04e4 * h * (0.02 + h) / (0.391 + h)
    fr_n = (t / t0) ** -0.5 * (9 + 280 * h * np.exp(-4.170 * ((t / t0) ** (-1 / 3) - 1)))
    return float(8.686 * f**2 * (1.84e-11 * (t / t0) ** 0.5 + (t / t0) ** -2.5 * (
        0.01275 * np.exp(-2239.1 / t) / (fr_o + f**2 / fr_o)
        + 0.1068 * np.exp(-3352.0 / t) / (fr_n + f**2 / fr_n))))


#: The band the RT60 is compared in: the 500 Hz, 1 kHz and 2 kHz octaves.
BAND = (354.0, 2828.0)
BAND_INDICES = [BANDS_HZ.index(f) for f in (500, 1000, 2000)]


def eyring_rt60(size: tuple[float, float, float], mats: dict[str, str]) -> float:
    """Eyring's RT60 with the area-weighted mean absorption over the 500 Hz to 2 kHz bands
    and the air term 4 m V (the engine models air absorption: with frequency-flat walls its
    4 kHz band decays about 25% faster than its 500 Hz band)."""
    lx, ly, lz = size
    volume = lx * ly * lz
    areas = {"floor": lx * ly, "ceiling": lx * ly, "wall": 2 * (lx + ly) * lz}
    surface = sum(areas.values())
    alpha = sum(areas[k] * np.mean([get_material(m).absorption[b] for b in BAND_INDICES])
                for k, m in mats.items()) / surface
    m_air = np.mean([air_attenuation_db_per_m(BANDS_HZ[b]) for b in BAND_INDICES]) / (
        10 * np.log10(np.e))
    return 0.161 * volume / (-surface * np.log(1 - alpha) + 4 * m_air * volume)


def measured_rt60(size: tuple[float, float, float], mats: dict[str, str], n: int = 4) -> float:
    """RT60 in the 500 Hz to 2 kHz band, per ear, averaged over ears and ``n`` pairs spread
    over the room (positions matter in a room that is not perfectly diffuse)."""
    sim = AcousticSimulator(shoebox(size, **mats), EngineConfig(length=int(2.5 * FS)))
    lx, ly, _ = size
    rng = np.random.default_rng(0)
    src = rng.uniform([0.6, 0.6], [lx - 0.6, ly - 0.6], (n, 2))
    rcv = np.column_stack([rng.uniform([0.6, 0.6], [lx - 0.6, ly - 0.6], (n, 2)),
                           rng.uniform(0, 2 * np.pi, n)])
    values = metrics.rt60(sim.render(src, rcv), FS, band=BAND)
    assert np.isfinite(values).all()
    return float(values.mean())


@pytest.mark.parametrize("mats", [
    # Hard: bare concrete (no transmission), Eyring about 3.1 s.
    {"floor": "concrete_floor", "wall": "concrete", "ceiling": "concrete"},
    # Soft: carpet, brick walls (scattering 0.3-0.45: a diffuse field, Eyring's assumption),
    # perforated gypsum ceiling; Eyring about 0.26 s.
    SOFT,
], ids=["hard", "soft"])
def test_rt60_within_25_percent_of_eyring(mats: dict[str, str]) -> None:
    size = (6.0, 5.0, 3.0)
    predicted = eyring_rt60(size, mats)
    measured = measured_rt60(size, mats)
    assert abs(measured / predicted - 1) < 0.25, (measured, predicted)


def test_rt60_grows_with_volume() -> None:
    small, large = (4.0, 3.0, 2.5), (10.0, 8.0, 4.0)
    assert eyring_rt60(large, SOFT) > 1.5 * eyring_rt60(small, SOFT)
    assert measured_rt60(large, SOFT, n=2) > 1.3 * measured_rt60(small, SOFT, n=2)


def test_energy_decays_over_time(room: AcousticSimulator) -> None:
    sim = AcousticSimulator(room.scene, EngineConfig(length=8000))
    w = sim.render(np.array([[2.0, 2.0]]), np.array([[6.0, 4.0, 1.0]]))[0]
    # 50 ms windows from 50 to 300 ms (the room's RT60 is about 0.26 s: 35 dB down at 300 ms)
    windows = (w[:, 800:4800].reshape(2, 5, 800) ** 2).sum(axis=(0, 2))
    assert (np.diff(windows) < 0).all(), windows
    assert windows[-1] < 1e-2 * windows[0]


def test_drr_falls_with_distance(room: AcousticSimulator) -> None:
    drr = [metrics.drr(render_one(room, (1.0 + d, 3.0), (1.0, 3.0, 0.0))).mean()
           for d in (1.0, 2.0, 5.0)]
    assert drr[0] > drr[1] + 2.0 and drr[1] > drr[2] + 2.0, drr


# ---------------------------------------------------------------------------- echoes, groups
def test_echo_hears_the_near_wall_on_the_side_it_is(room: AcousticSimulator) -> None:
    """An agent 1 m from the x = 0 wall: facing +y the wall is on its left, facing -y on its
    right. The four headings of one position are one engine call."""
    calls: list[tuple[int, int]] = []
    poses = np.array([[1.0, 3.0, k * np.pi / 2] for k in range(4)])
    echoes = room.echoes(poses, progress=lambda done, total: calls.append((done, total)))
    assert echoes.shape == (4, 2, 4000) and echoes.dtype == np.float32
    assert calls == [(4, 4)]
    wall = (echoes[:, :, int(0.004 * FS): int(0.008 * FS)] ** 2).sum(-1)  # 2 m round trip
    level = 10 * np.log10(wall)
    assert level[1, 0] - level[1, 1] > 5.0  # facing +y: left ear
    assert level[3, 1] - level[3, 0] > 5.0  # facing -y: right ear
    assert abs(level[0, 0] - level[0, 1]) < 2.0  # wall behind: both ears alike


def test_pairs_sharing_a_source_share_calls_and_keep_their_order(
        room: AcousticSimulator) -> None:
    src = np.array([[4.0, 3.0], [6.0, 2.0], [4.0, 3.0], [4.0, 3.0]])
    rcv = np.array([[4.0, 1.0, 0.0],  # source on its left
                    [2.0, 2.0, 0.0],
                    [4.0, 5.0, 0.0],  # source on its right
                    [2.0, 3.0, 0.0]])  # straight ahead
    calls: list[tuple[int, int]] = []
    w = room.render(src, rcv, progress=lambda done, total: calls.append((done, total)))
    # the three pairs of source (4, 3) take calls of 2 and 1 listeners (powers of two)
    assert [c[0] for c in calls] == [2, 3, 4] and calls[-1] == (4, 4)
    e = np.array([direct_energy_db(x.astype(np.float64)) for x in w])
    assert e[0, 0] - e[0, 1] > 4.0
    assert e[2, 1] - e[2, 0] > 4.0
    assert abs(e[3, 0] - e[3, 1]) < 1.0


def test_empty_queries_give_empty_outputs(room: AcousticSimulator) -> None:
    assert room.render(np.zeros((0, 2)), np.zeros((0, 3))).shape == (0, 2, 4000)
    assert room.echoes(np.zeros((0, 3))).shape == (0, 2, 4000)


def test_output_length_is_exactly_the_configured_length() -> None:
    scene = shoebox((5, 4, 3), **SOFT)
    for length in (1000, 40_000):  # shorter than the engine's IR, and longer (zero tail)
        w = AcousticSimulator(scene, EngineConfig(length=length)).render(
            np.array([[1.0, 1.0, 1.2]]), np.array([[3.0, 2.0, 0.5]]))
        assert w.shape == (1, 2, length) and w.dtype == np.float32
        assert np.isfinite(w).all() and np.abs(w).max() > 0
    assert not w[0, :, -1000:].any()  # the engine stops well before 2.5 s in a soft room


# ---------------------------------------------------------------------------- docs
def test_engine_module_example_runs() -> None:
    """The runnable example in ``activerir.acoustics.engine``'s docstring (issue 13)."""
    import doctest

    from activerir.acoustics import engine

    result = doctest.testmod(engine, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 5 and result.failed == 0


# ---------------------------------------------------------------------------- noise floor
def test_noise_floor_is_below_the_difference_between_pairs_and_falls_with_rays() -> None:
    """The engine is Monte-Carlo: two renders of a pair differ (in a gypsum-walled room with
    500 rays by about 3/4 of what two different pairs differ by); more rays, less noise."""
    scene = shoebox((8, 6, 3), floor="wood_floor", wall="gypsum", ceiling="ceiling_plasterboard")
    rng = np.random.default_rng(0)
    src = rng.uniform([0.5, 0.5], [7.5, 5.5], (4, 2))
    rcv = np.column_stack([rng.uniform([0.5, 0.5], [7.5, 5.5], (4, 2)),
                           rng.uniform(0, 2 * np.pi, 4)])
    sim = AcousticSimulator(scene, EngineConfig(length=8000))
    floor = noise_floor(sim, src, rcv, "cpu")
    mags = stft_mag(sim.render(src, rcv), "cpu")
    between_pairs = float(stft_l1(mags, mags.roll(1, dims=0)).mean())
    assert 0 < floor < between_pairs
    many_rays = AcousticSimulator(scene, EngineConfig(length=8000, indirect_rays=4000))
    assert noise_floor(many_rays, src, rcv, "cpu") < 0.8 * floor


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("src", "rcv", "match"), [
    ([[np.nan, 2.0]], [[3.0, 3.0, 0.0]], "source 0"),
    ([[2.0, 2.0]], [[3.0, 3.0, np.inf]], "receiver 0"),
    ([[9.0, 2.0]], [[3.0, 3.0, 0.0]], "outside the mesh bounds"),
    ([[2.0, 2.0, 3.5]], [[3.0, 3.0, 0.0]], "outside the mesh bounds"),
    ([[2.0, 2.0]], [[3.0, -1.0, 0.0]], "receiver 0"),
    ([[2.0, 2.0]], [[3.0, 3.0]], r"\(N, 3\)"),
    ([[2.0, 2.0], [1.0, 1.0]], [[3.0, 3.0, 0.0]], "matching 2 sources"),
])
def test_bad_poses_raise_value_error_naming_them(room: AcousticSimulator, src: list,
                                                 rcv: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        room.render(np.array(src), np.array(rcv))


def test_bad_echo_poses_raise(room: AcousticSimulator) -> None:
    with pytest.raises(ValueError, match="pose 1"):
        room.echoes(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, np.nan]]))
    with pytest.raises(ValueError, match="outside"):
        room.echoes(np.array([[1.0, 8.0, 0.0]]))


def test_material_database_without_density_is_a_clear_error_not_a_crash(
        tmp_path: Path) -> None:
    scene = shoebox((4, 3, 2.5), **SOFT)
    db = engine_material_database(scene.materials)
    del db["materials"][1]["density"]
    with pytest.raises(ValueError, match="density"):
        AcousticSimulator(scene, material_database=db)
    # What the check protects from: the engine itself only fails with a bare SystemError and
    # prints its reason on stderr; the wrapper's engine calls turn that into an EngineError.
    import rlr_audio_propagation as rlr

    out = _EngineOutput()
    ctx = _engine_call(out, "creating its context", rlr.Context, EngineConfig().engine_config())
    path = tmp_path / "materials.json"
    path.write_text(json.dumps(db))
    with pytest.raises(EngineError, match="loading the material database.*density"):
        _engine_call(out, "loading the material database", ctx.set_material_database_json,
                     str(path))


def test_engine_falling_back_to_its_default_material_is_an_error(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Without our check, a category matching no material makes the engine print a warning
    and use absorption 0.1 instead; the wrapper reads that warning and refuses."""
    import activerir.acoustics.engine as engine

    monkeypatch.setattr(engine, "validate_material_database", lambda db, categories=None: None)
    scene = shoebox((4, 3, 2.5), **SOFT)
    db = engine_material_database(["carpet", "perforated_gypsum"])  # no brick
    with pytest.raises(EngineError, match="material for mesh category '__brick__'.*not found"):
        AcousticSimulator(scene, material_database=db)


def test_material_database_problems_are_named() -> None:
    scene = shoebox((4, 3, 2.5), **SOFT)
    db = engine_material_database(["carpet", "perforated_gypsum"])  # no brick
    with pytest.raises(ValueError, match="__brick__.*matches no material"):
        AcousticSimulator(scene, material_database=db)
    bad = engine_material_database(scene.materials)
    bad["materials"][0]["absorption"][1] = 1.5
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        validate_material_database(bad)
    with pytest.raises(ValueError, match="materials"):
        validate_material_database({"material": []})
    with pytest.raises(KeyError, match="unknown material"):  # an unknown name never gets far
        engine_material_database(["carpet", "unobtainium"])


def test_unreadable_hrtf_file_fails_at_construction(tmp_path: Path) -> None:
    """The engine only prints "Error reading HRTF file" and renders with its built-in HRTF."""
    bogus = tmp_path / "bogus.sofa"
    bogus.write_text("not a SOFA file")
    with pytest.raises(EngineError, match="loading the HRTF.*Error reading HRTF"):
        AcousticSimulator(shoebox((4, 3, 2.5)), EngineConfig(hrtf_sofa=str(bogus)))


def test_engine_config_validation(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(THREADS_VAR, raising=False)
    assert EngineConfig().thread_count == os.cpu_count()
    assert EngineConfig(threads=1).thread_count == 1
    monkeypatch.setenv(THREADS_VAR, "3")
    assert EngineConfig().thread_count == 3 and EngineConfig(threads=2).thread_count == 2
    monkeypatch.setenv(THREADS_VAR, "-2")
    with pytest.raises(ValueError, match=rf"\${THREADS_VAR}='-2': expected a positive"):
        EngineConfig().thread_count  # noqa: B018 - the property reads the variable
    monkeypatch.delenv(THREADS_VAR)
    for bad in ({"indirect_rays": 0}, {"length": -5}, {"threads": -1}, {"ear_height": np.nan},
                {"hrtf_sofa": "/nonexistent/file.sofa"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EngineConfig(**bad)
    with pytest.raises(ValueError, match="ear height"):
        AcousticSimulator(shoebox((4, 3, 1.2)), EngineConfig())


# ---------------------------------------------------------------------------- diagnostics
def test_engine_output_stays_off_stdout(capfd: pytest.CaptureFixture[str]) -> None:
    sim = AcousticSimulator(shoebox((4, 3, 2.5), **SOFT), EngineConfig(length=500))
    sim.render(np.array([[1.0, 1.0]]), np.array([[3.0, 2.0, 0.0]]))
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""
    print("after")  # and the real stdout works again
    assert capfd.readouterr().out == "after\n"


def test_mesh_with_a_hole_warns_with_the_efficiency() -> None:
    closed = shoebox((6, 5, 3), **SOFT)
    keep = np.ones(len(closed.faces), bool)
    keep[[2, 3]] = False  # no ceiling
    leaky = Scene("leaky", closed.vertices, closed.faces[keep], closed.face_label[keep],
                  closed.face_material[keep], closed.materials)
    rng = np.random.default_rng(0)
    src = rng.uniform([0.5, 0.5], [5.5, 4.5], (8, 2))  # distinct sources: 8 engine calls
    rcv = np.column_stack([rng.uniform([0.5, 0.5], [5.5, 4.5], (8, 2)), np.zeros(8)])
    config = EngineConfig(length=500)
    with pytest.warns(RuntimeWarning, match=r"efficiency 0\.\d+.*holes"):
        AcousticSimulator(leaky, config).render(src, rcv)
    sim = AcousticSimulator(closed, config)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim.render(src, rcv)
    assert 0.0 < sim.ray_efficiency <= 1.0


def test_bench_engine_reports_both_timings() -> None:
    # the median over three rounds: one round's ratio reached 2.4 on two cores shared with a
    # two-process training
    result = bench_engine(shoebox((6, 5, 3), **SOFT), n_pairs=3,
                          config=EngineConfig(length=2000), rounds=3)
    assert result["engine_ms_per_rir"] > 0 and result["wrapper_ms_per_rir"] > 0
    assert result["overhead_ratio"] == pytest.approx(
        result["wrapper_ms_per_rir"] / result["engine_ms_per_rir"])
    assert result["n_pairs"] == 3 and result["threads"] == EngineConfig().thread_count
    assert (result["indirect_rays"], result["length"], result["sample_rate"]) == (500, 2000, FS)
    assert result["scene"] == "shoebox-6x5x3"
    # one engine call per pair on both sides: about 1 (0.76-1.24 measured on 2 loaded cores,
    # 1.01 in BENCHMARKS.md); a wrapper that rendered twice would give 2
    assert 0.5 < result["overhead_ratio_median"] < 1.8


def test_regression_second_render_is_an_independent_monte_carlo_draw() -> None:
    """Opening a fresh engine context per listener count (the fix for the engine crashing when
    the count changed in place) made every render start from the same random state: the
    dataset's second render of its evaluation queries equalled the first and its stored noise
    floor was 0. Contexts now live as long as the simulator, one per listener count."""
    scene = shoebox((6, 5, 3), **SOFT)
    # one engine thread: the new context's draws repeat, so this test's outcome is the same on
    # every run (with several threads it was not, and a 1.504 dB gap failed a CI run once)
    sim = AcousticSimulator(scene, EngineConfig(indirect_rays=1000, length=4000, threads=1))
    src = np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [4.0, 3.0]])
    rcv = np.array([[3.0, 2.0, 0.0], [5.0, 4.0, 1.0], [2.0, 4.0, 2.0], [1.5, 1.5, 0.0]])
    first, second = sim.render(src, rcv), sim.render(src, rcv)
    assert np.abs(first - second).max() > 0
    # ... of the same responses: the ears' energies agree within 1.5 dB on average. Measured
    # spread (one thread, 1,000 rays, 24 independent pairs of renders from one context): mean
    # gap 0.42 dB, largest 0.80; this context's first pair gives 0.41. The bound is the largest
    # plus 0.7 dB (1.9x it). At 200 rays the gap had a tail past 1.5 dB.
    energy = [10 * np.log10((w.astype(np.float64) ** 2).sum(-1)) for w in (first, second)]
    assert np.abs(energy[0] - energy[1]).mean() < 1.5
    # a listener count seen before reuses its context (no growth per call)
    sim.render(src[:1], rcv[:1])
    assert sorted(sim._contexts) == [1, 2]


def test_regression_unclosed_simulator_leaves_no_resource_warning() -> None:
    """A simulator that was never closed left a ResourceWarning about an unclosed file (the
    temporary file that catches the engine's C++ output) when it was collected (issue 12).
    A finaliser closes it now; ``with`` and ``close()`` (idempotent) close it at once."""
    import gc

    scene = shoebox((4, 3, 2.5), **SOFT)
    config = EngineConfig(indirect_rays=50, length=500)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim = AcousticSimulator(scene, config)
        sim.render(np.array([[1.0, 1.0]]), np.array([[3.0, 2.0, 0.0]]))
        del sim
        gc.collect()
    assert not [w for w in caught if issubclass(w.category, ResourceWarning)], \
        [str(w.message) for w in caught]
    with AcousticSimulator(scene, config) as sim:
        sim.echoes(np.array([[1.0, 1.0, 0.0]]))
    assert sim._out._file.closed
    sim.close()  # again: nothing happens
    with pytest.raises(EngineError, match="was closed"):
        sim.echoes(np.array([[1.0, 1.0, 0.0]]))


def test_regression_leak_warning_does_not_depend_on_the_thread_count() -> None:
    """With one engine thread a single render of a leaky mesh warned; with several it did not,
    because several-thread readings can be racy and the warning waited for 4 engine calls
    (issue 12). A low reading from fewer calls is now measured again with one thread."""
    closed = shoebox((6, 5, 3), **SOFT)
    keep = np.ones(len(closed.faces), bool)
    keep[[2, 3]] = False  # no ceiling
    leaky = Scene("leaky", closed.vertices, closed.faces[keep], closed.face_label[keep],
                  closed.face_material[keep], closed.materials)
    src, rcv = np.array([[1.0, 1.0]]), np.array([[4.0, 3.0, 0.0]])
    for threads in (1, 2):
        config = EngineConfig(length=500, threads=threads)
        with AcousticSimulator(leaky, config) as sim, pytest.warns(
                RuntimeWarning, match=r"efficiency 0\.\d+.*holes"):
            sim.render(src, rcv)
        with AcousticSimulator(closed, config) as sim, warnings.catch_warnings():
            warnings.simplefilter("error")
            for _ in range(3):  # single renders, each a new chance of a racy reading
                sim.render(src, rcv)
