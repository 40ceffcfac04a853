"""Pictures of a scene: a top-down plan (materials, furniture, rooms, navigation graph) and
sample RGB-D views from the camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from activerir.io import atomic_path
from activerir.scenes.materials import LABELS, MATERIALS, label_index
from activerir.scenes.scene import Scene

_ORDER = ["floor", "rug", "bed", "sofa", "table", "counter", "bathtub", "cabinet", "shelf",
          "curtain", "door", "window", "wall"]


def plan_axes(ax, scene: Scene, grid=None, legend: bool = True) -> None:  # noqa: ANN001
    """Draw the top-down plan of ``scene`` (and its navigation graph) on a matplotlib axes."""
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.patches import Patch

    tri = scene.vertices[scene.faces]
    nz = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    top_z = tri[:, :, 2].max(1)
    used: dict[str, tuple[float, float, float]] = {}
    for lab in _ORDER:
        sel = (scene.face_label == label_index(lab)) & (np.abs(nz) > 1e-9)
        if lab != "floor":
            sel &= top_z < scene.ceiling_height - 0.05  # never the ceiling slab
        if lab == "floor":
            sel &= top_z < 0.05
        if not sel.any():
            continue
        order = np.argsort(top_z[sel])
        cols = []
        for m in scene.face_material[sel][order]:
            name = scene.materials[m]
            c = tuple(np.array(MATERIALS[name].color) / 255.0)
            used[f"{lab}: {name}"] = c
            cols.append(c if lab != "wall" else tuple(0.35 * np.array(c)))
        ax.add_collection(PolyCollection(tri[sel][order][:, :, :2], facecolors=cols,
                                         edgecolors="none"))
    for room in scene.rooms:
        x0, y0, x1, y1 = max(room.rects, key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        ax.text(0.5 * (x0 + x1), 0.5 * (y0 + y1), room.kind, ha="center", va="center",
                fontsize=7, color="black", alpha=0.8,
                bbox={"facecolor": "white", "alpha": 0.5, "lw": 0, "pad": 1})
    if grid is not None:
        src, k = np.nonzero(grid.neighbors[:, :2] >= 0)
        segs = np.stack([grid.nodes[src], grid.nodes[grid.neighbors[src, k]]], axis=1)
        ax.add_collection(LineCollection(segs, colors="tab:blue", linewidths=0.6, alpha=0.7))
        ax.plot(grid.nodes[:, 0], grid.nodes[:, 1], ".", ms=3, color="tab:blue")
    lo, hi = scene.bounds
    ax.set_xlim(lo[0] - 0.3, hi[0] + 0.3)
    ax.set_ylim(lo[1] - 0.3, hi[1] + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if legend:
        handles = [Patch(color=c, label=k) for k, c in list(used.items())[:18]]
        ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))


def show_scene(scene: Scene, out: str | Path, views: int = 4, seed: int = 0) -> Path:
    """Write a PNG: the plan with the navigation graph, and ``views`` RGB-D views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.scenes.navgrid import build_navgrid
    from activerir.vision.camera import CameraConfig, RGBDCamera

    grid = build_navgrid(scene)
    rng = np.random.default_rng(seed)
    pick = rng.choice(grid.num_nodes, size=min(views, grid.num_nodes), replace=False)
    poses = np.column_stack([grid.nodes[pick], rng.integers(4, size=len(pick)) * np.pi / 2])
    rgb, depth = RGBDCamera(scene, CameraConfig(size=128)).render_batch(poses)

    n = len(pick)
    fig = plt.figure(figsize=(4 + 2.2 * max(n, 1), 6.5))
    gs = fig.add_gridspec(2, max(n, 1) + 2)
    ax = fig.add_subplot(gs[:, :2])
    plan_axes(ax, scene, grid)
    for i, (x, y, th) in enumerate(poses):
        ax.annotate("", xy=(x + 0.8 * np.cos(th), y + 0.8 * np.sin(th)), xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5})
        ax.text(x, y, str(i + 1), color="red", fontsize=9, fontweight="bold")
        a1 = fig.add_subplot(gs[0, i + 2])
        a1.imshow(rgb[i])
        a1.set_title(f"view {i + 1} RGB", fontsize=8)
        a1.axis("off")
        a2 = fig.add_subplot(gs[1, i + 2])
        a2.imshow(depth[i], cmap="viridis")
        a2.set_title("depth (m)", fontsize=8)
        a2.axis("off")
    fig.suptitle(f"{scene.name}: {scene.kind}, {scene.floor_area:.0f} m² floor, "
                 f"{len(scene.rooms)} rooms, {grid.num_nodes} nodes", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out


__all__ = ["LABELS", "plan_axes", "show_scene"]
