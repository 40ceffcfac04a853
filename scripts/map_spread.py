"""The spread of the energy maps the map tests bound, over independent engine draws.

    python scripts/map_spread.py --renderer default --draws 20            # make demo's map
    python scripts/map_spread.py --renderer default --draws 3 --every-source

The context is the committed policy's exploration of the tiny test scene (``data/tiny``,
``activerir build-data --profile tiny --split test``): with ``--every-source`` the paper's
budgets (T 200, N 20, as ``tests/test_explore.py``'s every-source map) and each node as the
source; otherwise ``make demo``'s (T 60, N 10) and its source, the node nearest the samples'
centre. The engine's maps are drawn anew each time (two engine threads, unseeded), which is
the spread the tests' bounds have to sit inside. Prints one JSON object as its last line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--renderer", default="default", help="a renderer spec or .pt")
    p.add_argument("--draws", type=int, default=20)
    p.add_argument("--every-source", action="store_true")
    p.add_argument("--root", default="data")
    a = p.parse_args()
    from activerir.data.build import load_split
    from activerir.models.pretrained import default_policy
    from activerir.product.acoustic_map import compute_map, every_source_r
    from activerir.product.explore import ExploreConfig, explore
    from activerir.product.room import RoomAcoustics

    scene_id = load_split("test", "tiny", a.root)[0].scene_id
    budgets = {} if a.every_source else {"time_budget": 60, "sample_budget": 10}
    cfg = ExploreConfig(scene=scene_id, agent=str(default_policy()), profile="tiny",
                        root=a.root, seed=0, **budgets)
    explored, _ = explore(cfg, Path(tempfile.mkdtemp()) / "room.acx")
    room = RoomAcoustics(explored, renderer=a.renderer)
    if a.every_source:
        draws = []
        for _ in range(a.draws):
            r = np.array(every_source_r(room, "energy", renders=4)["r"], float)
            draws.append({"median": float(np.median(r)), "min": float(r.min()),
                          "share_r_ge_0.85": float(np.mean(r >= 0.85))})
        out = {"renderer": a.renderer, "every_source": draws}
    else:
        centre = explored.context.poses[:, :2].mean(axis=0)
        source = room.nodes[int(np.argmin(np.linalg.norm(room.nodes - centre, axis=1)))]
        maps = [compute_map(room, source, "energy").summary() for _ in range(a.draws)]
        r = np.array([m["pearson_r"] for m in maps])
        worst = np.array([m["max_abs_error"] for m in maps])
        out = {"renderer": a.renderer, "draws": a.draws,
               "r": [float(r.min()), float(np.median(r)), float(r.max())],
               "worst_db": [float(worst.min()), float(np.median(worst)), float(worst.max())]}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
