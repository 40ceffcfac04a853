"""The navigation grid: nodes where the agent fits, edges only for free straight moves."""

from __future__ import annotations

import numpy as np
import pytest

from activerir.scenes.materials import label_index
from activerir.scenes.navgrid import (
    NavConfig,
    build_navgrid,
    fit_navgrid,
    navgrid_report,
    scene_navgrid,
)
from activerir.scenes.scene import Scene, box_faces, shoebox


def _with_box(room: Scene, lo, hi) -> Scene:
    v, f = box_faces(np.array(lo, float), np.array(hi, float))
    mats = room.materials + ("wood",)
    return Scene(name="room+box", vertices=np.concatenate([room.vertices, v]),
                 faces=np.concatenate([room.faces, f + len(room.vertices)]),
                 face_label=np.concatenate([room.face_label,
                                            np.full(len(f), label_index("table"))]),
                 face_material=np.concatenate([room.face_material,
                                               np.full(len(f), len(mats) - 1)]),
                 materials=mats)


def test_shoebox_grid_is_full_and_connected():
    g = build_navgrid(shoebox((5, 4, 3)))
    assert g.num_nodes == 20
    assert np.isfinite(g.geodesic).all()
    assert g.geodesic.max() == pytest.approx(7.0)  # corner to corner: 4 + 3 moves
    # headings: +x neighbour has x + 1
    a = g.node_at((0.5, 0.5))
    assert tuple(g.nodes[g.neighbors[a, 0]]) == (1.5, 0.5)
    assert tuple(g.nodes[g.neighbors[a, 1]]) == (0.5, 1.5)
    assert g.neighbors[a, 2] == -1 and g.neighbors[a, 3] == -1  # walls behind


def test_agent_radius_keeps_nodes_off_walls():
    # a 0.3 m clearance from the wall is fine, 0.15 m is not
    assert build_navgrid(shoebox((1.6, 1.0, 3)), NavConfig(offset=0.3)).num_nodes == 2
    with pytest.raises(ValueError, match="no navigable node"):
        build_navgrid(shoebox((1.6, 1.0, 3)), NavConfig(offset=0.15))


def test_furniture_removes_nodes_and_blocks_moves():
    room = shoebox((5, 3, 3))
    # a table covering the node (2.5, 1.5) and the moves through it
    g = build_navgrid(_with_box(room, (2.1, 1.1, 0.0), (2.9, 1.9, 0.75)))
    full = build_navgrid(room)
    assert full.num_nodes == 15 and g.num_nodes == 14
    with pytest.raises(ValueError, match="not a navigation node"):
        g.node_at((2.5, 1.5))
    # a thin shelf between (0.5, 0.5) and (1.5, 0.5) blocks that move only
    g2 = build_navgrid(_with_box(room, (0.95, 0.0, 0.0), (1.05, 0.8, 1.8)))
    a, b = g2.node_at((0.5, 0.5)), g2.node_at((1.5, 0.5))
    assert g2.neighbors[a, 0] == -1 and g2.neighbors[b, 2] == -1
    assert g2.geodesic[a, b] == pytest.approx(3.0)  # around the shelf


def test_bad_pose_names_it():
    g = build_navgrid(shoebox((3, 3, 3)))
    with pytest.raises(ValueError, match="finite"):
        g.node_at((np.nan, 1.0))
    with pytest.raises(ValueError, match=r"\(7\.0, 7\.0\)"):
        g.node_at((7.0, 7.0))


# ------------------------------------------------------------------ issue 12: a user's own mesh
def _in(box: tuple[float, float, float, float], pts: np.ndarray) -> np.ndarray:
    x0, x1, y0, y1 = box
    return (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)


def _moves_through(grid, box: tuple[float, float, float, float]) -> int:
    """How many moves of ``grid`` cross the footprint ``box`` (a door opening)."""
    src, k = np.nonzero(grid.neighbors[:, :2] >= 0)
    a, b = grid.nodes[src], grid.nodes[grid.neighbors[src, k]]
    t = np.linspace(0.0, 1.0, 41)
    pts = a[:, None] + t[None, :, None] * (b - a)[:, None]  # (E, 41, 2)
    return int(_in(box, pts.reshape(-1, 2)).reshape(len(a), -1).any(1).sum())


@pytest.fixture(scope="module")
def flat(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    from flat_mesh import FLAT_LABEL_MAP, build_flat_glb

    return Scene.from_mesh(build_flat_glb(tmp_path_factory.mktemp("flat") / "flat.glb"),
                           FLAT_LABEL_MAP)


def test_regression_default_lattice_drops_the_guest_bedroom_and_says_so(flat: Scene) -> None:
    """On the imported two-bedroom flat the 1 m lattice at k + 0.5 m puts its nodes 0.1 m from
    the guest door's jambs and its guest-room columns on the bed and in the wall: the guest
    bedroom became small components that were silently discarded. The default lattice still
    does that (generated scenes keep it), but ``grid.dropped`` now says what was lost."""
    from flat_mesh import BEHIND_GUEST_BED, DOORS, FREE_GUEST

    g = build_navgrid(flat)
    assert g.fit is None and _moves_through(g, DOORS["guest"]) == 0
    d = g.dropped
    assert d is not None and len(d.components) >= 1
    # What the feature promises: the guest bedroom (x 1.6..4.5, y 5.15..9; lattice points at
    # least 0.35 m inside it) has no kept node, and its nodes are reported as discarded. Other
    # single nodes may be discarded too, depending on whether a ray 0.1 m from a jamb hits on
    # this machine's floating point; this test does not turn on that.
    guest = (1.6, 4.5, 5.15, 9.0)
    assert not _in(guest, g.nodes).any()
    lost = np.concatenate(d.components)
    assert _in(guest, lost).sum() >= 2
    for p in (FREE_GUEST, BEHIND_GUEST_BED):  # its floor is reported as not reached
        assert np.abs(d.unreached - np.array(p)).max(1).min() < d.cell
    assert d.unreached_area > 3.0 and d.free_area > 25.0
    assert "not reached" in d.summary() and "discarded" in d.summary()


def test_regression_fitted_grid_reaches_the_strip_behind_the_bed(flat: Scene) -> None:
    """A bed across the guest bedroom cut its row of nodes; the strip behind it (reached by a
    0.8 m passage beside the bed) became a 2-node component that was discarded. The fitted
    lattice shift keeps the strip in the one graph, nothing is discarded."""
    from flat_mesh import FREE_LIVING, GUEST_STRIP

    g = scene_navgrid(flat)  # an imported mesh: fitted
    assert g.fit is not None and g.fit.nodes == g.num_nodes > g.fit.base_nodes
    assert g.fit.tried == 400 and g.config.offset == g.fit.offset != (0.5, 0.5)
    strip = np.flatnonzero(_in(GUEST_STRIP, g.nodes))
    assert len(strip) >= 2
    home = int(np.argmin(np.linalg.norm(g.nodes - np.array(FREE_LIVING), axis=1)))
    assert np.isfinite(g.geodesic[home, strip]).all()
    d = g.dropped
    assert d is not None and d.components == () and d.unreached_area < 1.5
    assert d.unreached_area < build_navgrid(flat).dropped.unreached_area / 3


def test_regression_every_door_of_the_flat_is_passable(flat: Scene) -> None:
    """The guest door (0.8 m, jambs at x 2.6 and 3.4) could not be passed: the lattice's
    columns x = 2.5 and 3.5 fall 0.1 m from the jambs. With the fitted shift a move crosses
    every door of the flat."""
    from flat_mesh import DOORS

    g = scene_navgrid(flat)
    for name, box in DOORS.items():
        assert _moves_through(g, box) >= 1, name


def test_fit_leaves_generated_scenes_and_fitting_scenes_alone() -> None:
    """Generated scenes keep the default lattice their datasets were built on; a scene the
    default lattice already fits keeps it when fitted too (ties go to the configured offset)."""
    from activerir.scenes.generator import generate_scene

    scene = generate_scene(3, kind="apartment")
    a, b = scene_navgrid(scene), build_navgrid(scene)
    assert a.fit is None and np.array_equal(a.nodes, b.nodes)
    assert np.array_equal(a.neighbors, b.neighbors)
    box = shoebox((5, 4, 3))
    f = fit_navgrid(box)
    assert f.fit is not None and f.fit.offset == (0.5, 0.5) and f.num_nodes == 20
    assert f.dropped is not None and f.dropped.components == ()
    assert f.dropped.unreached_area == 0.0 and f.dropped.free_area > 12.0
    report = navgrid_report(f)
    assert report["discarded_nodes"] == 0 and report["nodes"] == 20


def test_show_scene_draws_what_the_grid_dropped(flat: Scene) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.vision.show import plan_axes

    fig, ax = plt.subplots()
    plan_axes(ax, flat, build_navgrid(flat))
    labels = [c.get_label() for c in ax.collections] + [ln.get_label() for ln in ax.lines]
    plt.close(fig)
    assert "free floor no node reaches" in labels and "discarded nodes" in labels
