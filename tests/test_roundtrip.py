"""Acceptance 4: a generated scene exported as a mesh and imported with ``Scene.from_mesh``
navigates and sounds like the original.

The engine is Monte-Carlo, so "sounds like" means: the STFT L1 between renders of the original
and of the import is no larger than the noise floor measured the same way (between two renders
of the original). Both are the same statistic when the import is faithful, so the test allows
the spread of a 16-pair mean (seen: 0.8 to 1.06 times the floor over repeats with 12 pairs);
an import with the wrong materials lands near 10 times the floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from activerir.acoustics.engine import AcousticSimulator, EngineConfig
from activerir.acoustics.spectrogram import stft_l1, stft_mag
from activerir.scenes.generator import generate_scene
from activerir.scenes.navgrid import build_navgrid
from activerir.scenes.scene import Scene
from activerir.scenes.splits import split_specs

N_PAIRS = 16
#: How far above the noise floor a faithful import's mean L1 may come by chance (see above).
SPREAD = 1.3


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scene, Scene, Path]:
    spec = split_specs("train", tiny=True)[0]
    original = generate_scene(spec.seed, kind=spec.kind, area=spec.area, name=spec.name)
    obj = original.export_mesh(tmp_path_factory.mktemp("roundtrip") / f"{spec.name}.obj")
    return original, Scene.from_mesh(obj), obj


def test_import_keeps_geometry_labels_and_materials(scenes: tuple[Scene, Scene, Path]) -> None:
    original, imported, _ = scenes
    assert imported.kind == "imported" and imported.rooms == () and imported.furniture == ()
    assert len(imported.faces) == len(original.faces)
    assert imported.floor_area == pytest.approx(original.floor_area, rel=1e-9)
    np.testing.assert_allclose(imported.bounds, original.bounds, atol=1e-6)

    def faces(s: Scene) -> list[tuple]:
        tri = np.round(s.vertices[s.faces], 5).reshape(len(s.faces), -1)
        return sorted(zip(map(tuple, tri.tolist()), s.face_label.tolist(),
                          s.face_material_names(), strict=True))

    assert faces(imported) == faces(original)  # the same triangles, labels and materials


def test_import_has_the_same_navigation_grid(scenes: tuple[Scene, Scene, Path]) -> None:
    original, imported, _ = scenes
    a, b = build_navgrid(original), build_navgrid(imported)
    assert a.num_nodes >= 10
    np.testing.assert_array_equal(a.nodes, b.nodes)
    np.testing.assert_array_equal(a.ij, b.ij)
    np.testing.assert_array_equal(a.neighbors, b.neighbors)


def test_import_renders_rirs_within_the_noise_floor(scenes: tuple[Scene, Scene, Path]) -> None:
    original, imported, obj = scenes
    grid = build_navgrid(original)
    rng = np.random.default_rng(0)
    src = grid.nodes[rng.integers(grid.num_nodes, size=N_PAIRS)]
    rcv = np.column_stack([grid.nodes[rng.integers(grid.num_nodes, size=N_PAIRS)],
                           rng.integers(4, size=N_PAIRS) * np.pi / 2])
    cfg = EngineConfig(length=8000)
    sim = AcousticSimulator(original, cfg)
    first, second = stft_mag(sim.render(src, rcv)), stft_mag(sim.render(src, rcv))
    imp = stft_mag(AcousticSimulator(imported, cfg).render(src, rcv))
    floor = float(stft_l1(first, second).mean())
    roundtrip = 0.5 * float(stft_l1(first, imp).mean() + stft_l1(second, imp).mean())
    assert floor > 0
    assert roundtrip <= SPREAD * floor, (roundtrip, floor)
    # The comparison can tell: the same mesh with every surface painted block (hard) sounds
    # different. (Not gypsum: since rooms draw soft, medium and hard finishes, an all-gypsum
    # flat is about 2.2x the noise floor from the generated one.)
    wrong = Scene.from_mesh(obj, {"": "wall.painted_block"})
    off = stft_mag(AcousticSimulator(wrong, cfg).render(src, rcv))
    assert float(stft_l1(first, off).mean()) > 3 * floor
