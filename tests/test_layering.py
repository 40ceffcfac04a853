"""The package's shape holds: a lower stage never imports a higher one (issue 13), and no
module is over ``MAX_LINES`` lines (issue 23).

scenes -> acoustics / vision -> data -> env -> models -> agents -> training -> evaluation ->
product, with the top-level command-line, bench and demo modules (``activerir.cli``,
``activerir.bench``, ``activerir.demo``) above them all and the helpers ``activerir.io`` and
``activerir.cliargs`` below them all. A stage's own ``cli.py`` and ``bench.py`` belong to
their stage: they may import lower stages, never a higher one nor the top-level modules
(``product/cli.py`` took its error handler from ``activerir.cli``, which imports it: issue 23).
Imports inside functions count too: a lazy import still ties the lower stage to the higher one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import activerir

SRC = Path(activerir.__file__).parent

#: stage -> rank; stages of one rank (acoustics, vision) may import each other
RANK: dict[str, int] = {"io": -1, "cliargs": -1, "scenes": 0, "acoustics": 1, "vision": 1,
                        "data": 2, "env": 3, "models": 4, "agents": 5, "training": 6,
                        "evaluation": 7, "product": 8}
TOP = 9  # the top-level modules: cli, bench, demo (and the package's __init__)
#: the longest module the package may hold (style.md: modules of a few hundred lines)
MAX_LINES = 600

#: Upward imports left on purpose, (importer, imported), each with why.
KNOWN: set[tuple[str, str]] = set()


def rank(module: str) -> int:
    """The stage rank of ``activerir.<stage>...`` (TOP for the top-level modules)."""
    parts = module.split(".")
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
    caught, and so are a stage's cli importing a higher stage and a stage's bench importing the
    top-level cli; imports downward, within a rank and into ``io`` or ``cliargs`` are not, nor
    is the top-level cli importing anything."""
    pkg = tmp_path / "activerir"
    files = {
        "__init__.py": "",
        "io.py": "",
        "cli.py": "from activerir.training.ppo import PPOConfig\n",
        "cliargs.py": "from activerir.io import field_default\n",
        "scenes/__init__.py": "",
        "scenes/ok.py": "from activerir.io import atomic_path\nimport activerir.scenes.scene\n",
        "scenes/bad.py": "def f():\n    from activerir.training.ppo import gae\n    return gae\n",
        "acoustics/render.py": "from activerir.vision.camera import RGBDCamera\n",
        "data/uses_profile.py": "from activerir import env\n",
        "env/cli.py": "from activerir.evaluation import agents_eval\n",
        "product/cli.py": "from activerir.cliargs import user_errors\n",
        "product/bench.py": "def f():\n    from activerir.cli import main\n    return main\n",
        "training/ppo.py": "from activerir.models.policy import Policy\n",
    }
    for name, text in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(text)
    assert upward_imports(pkg) == [("activerir.data.uses_profile", "activerir.env", 1),
                                   ("activerir.env.cli", "activerir.evaluation", 1),
                                   ("activerir.product.bench", "activerir.cli", 2),
                                   ("activerir.scenes.bad", "activerir.training.ppo", 2)]


def long_modules(src: Path, limit: int = MAX_LINES) -> dict[str, int]:
    """{module path: lines} of every module over ``limit`` lines."""
    counts = {str(p.relative_to(src.parent)): len(p.read_text().splitlines())
              for p in sorted(src.rglob("*.py"))}
    return {p: n for p, n in counts.items() if n > limit}


def test_no_module_is_over_the_limit() -> None:
    found = long_modules(SRC)
    assert not found, (f"modules over {MAX_LINES} lines; split each into cohesive modules (and "
                       f"re-export what callers import from it): {found}")


def test_the_size_check_counts_lines(tmp_path: Path) -> None:
    pkg = tmp_path / "activerir"
    (pkg / "models").mkdir(parents=True)
    (pkg / "models" / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (pkg / "models" / "short.py").write_text("x = 1\n" * MAX_LINES)
    assert long_modules(pkg) == {"activerir/models/long.py": MAX_LINES + 1}
