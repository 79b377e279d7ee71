"""The package's modules form layers: each imports only modules of the layers below it (no circle), and
no module reaches into another's private names. Read from the source with `ast`, so a new import that
breaks the order fails here, not in a later refactor."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "zmp_pathfollow"

#: Bottom to top; a module may import any module of a lower layer (never its own layer or above).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors",),
    ("description",),
    ("gait",),
    ("model",),
    ("native",),
    ("controller", "disturbance", "impact"),
    ("analysis", "derivatives", "identification", "simulate"),
    ("speed",),
    ("design", "mujoco_engine", "peer", "plots", "poincare", "robustness", "viz"),
    ("walk", "bench"),
    ("cli",),
)
_LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    return rel.parts[0]


def _imports(path: Path) -> list[tuple[str, str | None]]:
    """(module of the package imported, name taken from it or None) for every import in the file."""
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level > 0 and node.module:  # from .x import y / from ..x import y
                found += [(node.module.split(".")[0], a.name) for a in node.names]
            elif node.level > 0:  # from . import x
                found += [(a.name, None) for a in node.names]
            elif node.module and node.module.startswith("zmp_pathfollow."):
                found += [(node.module.split(".")[1], a.name) for a in node.names]
            elif node.module == "zmp_pathfollow":
                found += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.Import):
            found += [(a.name.split(".")[1], None) for a in node.names if a.name.startswith("zmp_pathfollow.")]
    return found


SOURCES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def test_every_module_has_a_layer():
    names = {_module_name(p) for p in SOURCES}
    assert names <= set(_LAYER) | {"_stepper"}, names - set(_LAYER)


def _private_attributes(path: Path) -> list[str]:
    """`module._name` uses of the package's modules imported whole (`from . import analysis`,
    `from zmp_pathfollow import design`, `import zmp_pathfollow.simulate as sim`)."""
    tree = ast.parse(path.read_text())
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and ((node.level > 0 and not node.module)
                                                 or node.module == "zmp_pathfollow"):
            modules |= {a.asname or a.name for a in node.names}  # from . import x / from zmp_pathfollow import x
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("zmp_pathfollow."):
            modules |= {a.asname or a.name for a in node.names}  # from zmp_pathfollow.cli import design
        elif isinstance(node, ast.Import):
            modules |= {a.asname for a in node.names if a.asname and a.name.startswith("zmp_pathfollow.")}
    return [f"{node.value.id}.{node.attr}" for node in ast.walk(tree)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in modules
            and node.attr.startswith("_") and node.value.id != "_stepper"]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_import_only_lower_layers_and_no_private_names(path):
    own = _module_name(path)
    for module, name in _imports(path):
        if module == own or module == "_stepper":
            continue  # inside one module (a package's own parts), and the extension under native
        assert _LAYER[module] < _LAYER[own], f"{own} imports {module}: a layer at or above its own"
        assert name is None or not name.startswith("_"), f"{own} imports the private {module}.{name}"
    assert not _private_attributes(path), f"{own} uses private names of other modules: {_private_attributes(path)}"
