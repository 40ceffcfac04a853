"""Pictures of a scene: a top-down plan (materials, furniture, rooms, navigation graph) and
sample RGB-D views from the camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from activerir.io import save_figure_atomic
from activerir.scenes.materials import LABELS, MATERIALS, label_index
from activerir.scenes.scene import Scene

_ORDER = ["floor", "rug", "bed", "sofa", "table", "counter", "bathtub", "cabinet", "shelf",
          "curtain", "door", "window", "wall"]


def plan_axes(ax, scene: Scene, grid=None, legend: bool = True) -> list:  # noqa: ANN001
    """Draw the top-down plan of ``scene`` (and its navigation graph) on a matplotlib axes;
    returns the legend handles (one patch per surface label and material)."""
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
        # edges in the face colour hide the hairline seams between a quad's two triangles
        ax.add_collection(PolyCollection(tri[sel][order][:, :, :2], facecolors=cols,
                                         edgecolors=cols, linewidths=0.3,
                                         antialiaseds=False))
    for room in scene.rooms:
        x0, y0, x1, y1 = max(room.rects, key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
        ax.text(0.5 * (x0 + x1), 0.5 * (y0 + y1), room.kind, ha="center", va="center",
                fontsize=7, color="black", alpha=0.8,
                bbox={"facecolor": "white", "alpha": 0.5, "lw": 0, "pad": 1})
    if grid is not None:
        src, k = np.nonzero(grid.neighbors[:, :2] >= 0)
        segs = np.stack([grid.nodes[src], grid.nodes[grid.neighbors[src, k]]], axis=1)
        ax.add_collection(LineCollection(list(segs), colors="tab:blue", linewidths=0.6, alpha=0.7))
        ax.plot(grid.nodes[:, 0], grid.nodes[:, 1], ".", ms=3, color="tab:blue")
        _draw_dropped(ax, grid)
    lo, hi = scene.bounds
    ax.set_xlim(lo[0] - 0.3, hi[0] + 0.3)
    ax.set_ylim(lo[1] - 0.3, hi[1] + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    handles = [Patch(color=c, label=k) for k, c in list(used.items())[:18]]
    if legend:
        ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return handles


def _draw_dropped(ax, grid) -> None:  # noqa: ANN001
    """What the grid leaves out: free floor no node reaches (orange), discarded nodes (red x)."""
    from matplotlib.collections import PolyCollection

    dropped = getattr(grid, "dropped", None)
    if dropped is None:
        return
    if len(dropped.unreached):
        h = 0.5 * dropped.cell
        sq = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        ax.add_collection(PolyCollection(dropped.unreached[:, None] + sq[None],
                                         facecolors="tab:orange", edgecolors="none", alpha=0.45,
                                         label="free floor no node reaches"))
    if dropped.components:
        pts = np.concatenate(dropped.components)
        ax.plot(pts[:, 0], pts[:, 1], "x", ms=4, color="tab:red", label="discarded nodes")


def view_poses(scene: Scene, grid, views: int, seed: int = 0) -> np.ndarray:  # noqa: ANN001
    """``views`` poses (N, 3) worth looking from: nodes spread over the grid (farthest-point
    order from a seeded start), each facing its most open heading (largest mean depth), so
    the views show rooms rather than the wall in front of the agent."""
    from activerir.vision.camera import CameraConfig, RGBDCamera

    rng = np.random.default_rng(seed)
    n = min(views, grid.num_nodes)
    if n == 0:
        return np.zeros((0, 3))
    pick = [int(rng.integers(grid.num_nodes))]
    dist = np.linalg.norm(grid.nodes - grid.nodes[pick[0]], axis=1)
    while len(pick) < n:
        pick.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(grid.nodes - grid.nodes[pick[-1]], axis=1))
    headings = np.arange(4) * (np.pi / 2)
    cand = np.column_stack([np.repeat(grid.nodes[pick], 4, axis=0), np.tile(headings, n)])
    depth = RGBDCamera(scene, CameraConfig(size=32)).depth_batch(cand).reshape(n, 4, -1)
    best = depth.mean(axis=2).argmax(axis=1)
    return np.column_stack([grid.nodes[pick], headings[best]])


def show_scene(scene: Scene, out: str | Path, views: int = 4, seed: int = 0) -> Path:
    """Write a PNG: the plan with the navigation graph and a legend of the materials, and
    ``views`` RGB-D views (arrows on the plan mark where each is taken)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from activerir.scenes.navgrid import scene_navgrid
    from activerir.vision.camera import CameraConfig, RGBDCamera

    grid = scene_navgrid(scene)
    poses = view_poses(scene, grid, views, seed)
    cam = CameraConfig(size=128)
    rgb, depth = RGBDCamera(scene, cam).render_batch(poses)

    n = len(poses)
    cols = max(n, 1)
    fig = plt.figure(figsize=(7.5 + 2.3 * cols, 5.6))
    gs = fig.add_gridspec(2, cols + 2, width_ratios=[3.2, 1.1] + [1.0] * cols)
    ax = fig.add_subplot(gs[:, 0])
    handles = plan_axes(ax, scene, grid, legend=False)
    leg_ax = fig.add_subplot(gs[:, 1])
    leg_ax.axis("off")
    leg_ax.legend(handles=handles, fontsize=7, loc="center left",
                  title="surface: material", title_fontsize=7, frameon=False)
    vmax = float(min(cam.max_depth, max(depth.max(), 1.0)))
    for i, (x, y, th) in enumerate(poses):
        ax.annotate("", xy=(x + 0.8 * np.cos(th), y + 0.8 * np.sin(th)), xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5})
        ax.text(x - 0.15, y - 0.35, str(i + 1), color="red", fontsize=9, fontweight="bold")
        a1 = fig.add_subplot(gs[0, i + 2])
        a1.imshow(rgb[i])
        a1.set_title(f"view {i + 1}: RGB", fontsize=8)
        a1.axis("off")
        a2 = fig.add_subplot(gs[1, i + 2])
        im = a2.imshow(depth[i], cmap="viridis", vmin=0.0, vmax=vmax)
        a2.set_title(f"view {i + 1}: depth", fontsize=8)
        a2.axis("off")
        if i == n - 1:
            fig.colorbar(im, ax=a2, fraction=0.046, pad=0.04).set_label("m", fontsize=7)
    fit = "" if grid.fit is None else (f" at a fitted lattice shift {grid.fit.offset} "
                                       f"(default: {grid.fit.base_nodes} nodes)")
    dropped = "" if grid.dropped is None else (
        f"\ndropped (orange: free floor no node reaches, red x: discarded nodes): "
        f"{grid.dropped.summary()}")
    fig.suptitle(f"{scene.name}: {scene.kind}, {scene.floor_area:.0f} m² floor, "
                 f"{len(scene.rooms)} rooms, {grid.num_nodes} navigation nodes (blue){fit}, "
                 f"camera views (red){dropped}", fontsize=10)
    fig.tight_layout()
    return save_figure_atomic(fig, out, dpi=110)


__all__ = ["LABELS", "plan_axes", "show_scene"]
