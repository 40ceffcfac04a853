"""The package's stage order holds: a lower stage never imports a higher one (issue 13).

scenes -> acoustics / vision -> data -> env -> models -> agents -> training -> evaluation ->
product, with the command-line, bench and demo modules (``cli.py``, ``bench.py`` in any stage,
and the top-level modules) above them all and ``activerir.io`` below them all. Imports inside
functions count too: a lazy import still ties the lower stage to the higher one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import activerir

SRC = Path(activerir.__file__).parent

#: stage -> rank; stages of one rank (acoustics, vision) may import each other
RANK: dict[str, int] = {"io": -1, "scenes": 0, "acoustics": 1, "vision": 1, "data": 2,
                        "env": 3, "models": 4, "agents": 5, "training": 6, "evaluation": 7,
                        "product": 8}
TOP = 9  # cli.py / bench.py of any stage, and the top-level modules: cli, cliargs, demo, bench
ENTRY_POINTS = ("cli", "bench")

#: Upward imports left on purpose, (importer, imported), each with why.
KNOWN: set[tuple[str, str]] = set()


def rank(module: str) -> int:
    """The stage rank of ``activerir.<stage>...`` (TOP for entry points and top-level modules)."""
    parts = module.split(".")
    if parts[-1] in ENTRY_POINTS or parts[-1] == "__init__" and len(parts) == 2:
        return TOP
    return RANK.get(parts[1], TOP) if len(parts) > 1 else TOP


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every ``activerir`` import in the file, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "activerir":  # from activerir import io, load_context, ...
                out += [(node.lineno, f"activerir.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, node.module))
    return [(line, m) for line, m in out if m == "activerir" or m.startswith("activerir.")]


def upward_imports(src: Path) -> list[tuple[str, str, int]]:
    """(importer, imported, line) of every import from a lower stage into a higher one."""
    found = []
    for path in sorted(src.rglob("*.py")):
        rel = path.relative_to(src.parent).with_suffix("")
        importer = ".".join(rel.parts)
        if importer.endswith(".__init__") and len(rel.parts) > 2:
            importer = importer[: -len(".__init__")]
        for line, imported in imports(path):
            if rank(imported) > rank(importer):
                found.append((importer, imported, line))
    return found


def test_no_stage_imports_a_higher_one() -> None:
    found = upward_imports(SRC)
    unexpected = [f"{a} (line {n}) imports {b}" for a, b, n in found if (a, b) not in KNOWN]
    assert not unexpected, ("a lower stage imports a higher one; move the code that needs the "
                            "higher stage up (beside the CLI) or pass the value in:\n"
                            + "\n".join(unexpected))
    # a known exception that is gone should leave the list, so the list stays true
    stale = KNOWN - {(a, b) for a, b, _ in found}
    assert not stale, f"no longer imported, remove from KNOWN: {sorted(stale)}"


def test_the_check_fails_on_an_upward_import(tmp_path: Path) -> None:
    """A synthetic package: a scene module that imports training lazily, inside a function, is
    caught; imports downward, within a rank and into ``io`` are not; nor is a CLI importing
    anything."""
    pkg = tmp_path / "activerir"
    files = {
        "__init__.py": "",
        "io.py": "",
        "cli.py": "from activerir.training.ppo import PPOConfig\n",
        "scenes/__init__.py": "",
        "scenes/ok.py": "from activerir.io import atomic_path\nimport activerir.scenes.scene\n",
        "scenes/bad.py": "def f():\n    from activerir.training.ppo import gae\n    return gae\n",
        "acoustics/render.py": "from activerir.vision.camera import RGBDCamera\n",
        "data/uses_profile.py": "from activerir import env\n",
        "env/cli.py": "from activerir.evaluation import agents_eval\n",
        "training/ppo.py": "from activerir.models.policy import Policy\n",
    }
    for name, text in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(text)
    assert upward_imports(pkg) == [("activerir.data.uses_profile", "activerir.env", 1),
                                   ("activerir.scenes.bad", "activerir.training.ppo", 2)]
