"""The navigation grid: nodes where the agent fits, edges only for free straight moves."""

from __future__ import annotations

import numpy as np
import pytest

from activerir.scenes.materials import label_index
from activerir.scenes.navgrid import NavConfig, build_navgrid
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
