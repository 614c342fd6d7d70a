"""The package's layers point one way: no module imports one above it, late imports included.

Each module's imports (module level and inside functions) are read from its source with ``ast``,
so a cycle dodged by a function-level import fails here too. The layers, bottom up, are the
table below; a module may import its own layer (never in a cycle) and the layers below it.
``planar`` and ``spatial`` never import each other: what both need lives in ``core``.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxposture"

# Bottom up. A module belongs to the first entry that is a prefix of its dotted name.
LAYERS = [
    ["core"],
    ["planar", "spatial"],
    ["arms", "scene"],
    ["methods"],
    ["step"],
    ["rollout", "diagnosis"],
    ["batch"],
    ["scenarios"],
    ["sweep", "tune", "compare", "bench", "episode"],
    ["plotting", "viewer"],
    ["config"],
    ["cli"],
    ["__init__"],
]


def _modules() -> dict[str, Path]:
    """Dotted names below the package (``planar.geometry``, ``scenarios``, ``__init__``) → file."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        if parts == ["__init__"]:
            out["__init__"] = path
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _layer(name: str) -> int:
    if name == "__init__":
        return len(LAYERS) - 1
    for index, layer in enumerate(LAYERS):
        if any(name == top or name.startswith(top + ".") for top in layer):
            return index
    raise AssertionError(f"module {name} is in no layer: add it to LAYERS")


def _package_of(name: str, path: Path) -> list[str]:
    parts = [] if name == "__init__" else name.split(".")
    return parts if path.name == "__init__.py" else parts[:-1]


def _key(parts: list[str]) -> str:
    return ".".join(parts) if parts else "__init__"  # the package's own __init__


def _imports(name: str, path: Path) -> set[str]:
    """The package modules ``name`` imports, anywhere in its source (function bodies included).

    ``from X import a`` is an import of the module X.a where there is one, else of X itself."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "jaxposture" or alias.name.startswith("jaxposture."):
                    found.add(_key(alias.name.split(".")[1:]))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                package = _package_of(name, path)
                stem = package[: len(package) - node.level + 1] + (node.module.split(".") if node.module else [])
            elif node.module and (node.module == "jaxposture" or node.module.startswith("jaxposture.")):
                stem = node.module.split(".")[1:]
            else:
                continue
            for alias in node.names:
                found.add(_key(stem + [alias.name]) if _key(stem + [alias.name]) in MODULES else _key(stem))
    found.discard(name)
    unknown = found - set(MODULES)
    assert not unknown, f"{name} imports {sorted(unknown)}, which are not modules of the package"
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    mine = _layer(name)
    up = sorted(t for t in GRAPH[name] if _layer(t) > mine)
    assert not up, f"{name} (layer {LAYERS[mine]}) imports {up}, above it"


def test_planar_and_spatial_do_not_import_each_other():
    for name, targets in GRAPH.items():
        for kind, other in (("planar", "spatial"), ("spatial", "planar")):
            if name == kind or name.startswith(kind + "."):
                assert not any(t == other or t.startswith(other + ".") for t in targets), (name, targets)


def test_no_import_cycles():
    state: dict[str, int] = {}

    def visit(name, stack):
        state[name] = 1
        for target in GRAPH[name]:
            if state.get(target) == 1:
                cycle = stack[stack.index(target) :] + [target]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if state.get(target) is None:
                visit(target, stack + [target])
        state[name] = 2

    for name in sorted(GRAPH):
        if state.get(name) is None:
            visit(name, [name])


def test_the_reader_sees_late_imports(tmp_path):
    """An import inside a function counts (a cycle cannot be dodged that way), relative or absolute."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        "def f():\n    from ..rollout import rollout\n    import jaxposture.batch\n"
        "    from jaxposture import METHODS\n    from . import linalg\n    return rollout\n"
    )
    assert _imports("core.probe", probe) == {"rollout", "batch", "__init__", "core.linalg"}
