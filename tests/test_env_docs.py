"""The environment's docstring in Gymnasium's sections, its observation table matching the real
observation space (issue 13: it was one dense paragraph)."""

from __future__ import annotations

import re

from activerir.env.environment import ActiveAcousticSamplingEnv

SECTIONS = ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
            "Episode End", "Info", "Arguments")


def _section(doc: str, name: str) -> str:
    return doc.split(f"## {name}\n", 1)[1].split("\n    ## ", 1)[0]


def test_docstring_has_gymnasiums_sections_in_order() -> None:
    doc = ActiveAcousticSamplingEnv.__doc__ or ""
    at = [doc.find(f"## {s}\n") for s in SECTIONS]
    assert -1 not in at and at == sorted(at), dict(zip(SECTIONS, at, strict=True))


def test_observation_table_lists_the_spaces_keys_shapes_and_dtypes(tiny_data) -> None:
    env = ActiveAcousticSamplingEnv(scenes=tiny_data["test"], profile="tiny")
    rows = re.findall(r"^\s*\| (\w+) \| \(([^)]*)\) \| (\w+) \|",
                      _section(env.__doc__ or "", "Observation Space"), re.M)
    table = {key: (shape, dtype) for key, shape, dtype in rows if key != "key"}
    space = env.observation_space.spaces
    assert set(table) == set(space)
    sizes = {"H": env.tables.image_size, "S": env.config.map_size}
    f, t = env.tables.echo_shape[1:]
    sizes.update(F=f, T=t)
    for key, (shape, dtype) in table.items():
        dims = tuple(int(sizes.get(d.strip(), d.strip() or 0)) for d in shape.split(",")
                     if d.strip())
        assert dims == space[key].shape and dtype == str(space[key].dtype), key
    env.close()
