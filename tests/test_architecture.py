"""The layers of ehdjax (docs/architecture.md): every import points down, none in a
circle, and ``fitting`` uses only ``ehdjax``'s public API and ``ehdjax.internal``.

Static: the imports are read from the source (function-level ones included), nothing is
imported, so this runs in a fraction of a second.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Lowest first: a module may import from its own layer and from those before it.
LAYERS = ("_physics", "_numerics", "_experiment", "_commands")
# The package's public faces sit on top of every layer.
TOP = ("__init__", "internal", "cli", "observables")


def _modules(package: str) -> dict[str, Path]:
    out = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, resolved to absolute dotted names."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def _layer(module: str) -> int | None:
    """The index of an ehdjax module's layer (None: a public face on top)."""
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    return None


def _graph():
    mods = _modules("ehdjax")
    return mods, {name: {m for m in _imports(name, path) if m in mods and m != name}
                  for name, path in mods.items()}


def test_every_import_of_a_layer_points_down():
    mods, graph = _graph()
    upward = []
    for name, targets in graph.items():
        here = _layer(name)
        if here is None:
            continue
        for target in targets:
            there = _layer(target)
            if there is None or there > here:
                upward.append(f"{name} -> {target}")
    assert not upward, "imports from a layer above: " + ", ".join(sorted(upward))


def test_no_import_cycle():
    mods, graph = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node, path):
        state[node] = 1
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycles.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    # a subpackage's __init__ imports nothing, so any cycle found is between modules
    assert not cycles, "import cycles: " + "; ".join(cycles)


def test_the_layer_test_sees_an_upward_import(tmp_path):
    # The check itself must be able to fail: a physics module importing the numerics.
    path = tmp_path / "films.py"
    path.write_text("from .._numerics.linalg import LUFactors\n")
    targets = _imports("ehdjax._physics.films", path)
    assert "ehdjax._numerics.linalg" in targets
    assert _layer("ehdjax._numerics.linalg") > _layer("ehdjax._physics.films")


def test_fitting_uses_only_the_public_api_and_the_internal_surface():
    private = []
    for name, path in _modules("fitting").items():
        for module in _imports(name, path):
            if module.startswith("ehdjax.") and not (
                    module == "ehdjax.internal" or module.startswith("ehdjax.internal.")
                    or not module.split(".")[1].startswith("_")):
                private.append(f"{name} -> {module}")
    assert not private, "fitting imports private ehdjax modules: " + ", ".join(private)


def test_the_experiment_layer_stays_numpy_only():
    # Reading a file must not start JAX: the experiment layer's modules import JAX,
    # equinox or diffrax nowhere at module level (physics modules it uses included).
    mods, graph = _graph()
    heavy = ("jax", "equinox", "diffrax", "optimistix", "lineax")
    bad = []
    for name in mods:
        if _layer(name) != LAYERS.index("_experiment"):
            continue
        seen, todo = set(), [name]
        while todo:  # module-level imports only, followed through ehdjax
            current = todo.pop()
            if current in seen:
                continue
            seen.add(current)
            tree = ast.parse(mods[current].read_text())
            for node in tree.body:
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                bad += [f"{current} imports {n}" for n in names if n.split(".")[0] in heavy]
            todo += [t for t in graph[current] if _module_level(current, t, mods)]
    assert not bad, "; ".join(bad)


def _module_level(name: str, target: str, mods) -> bool:
    """Whether ``name`` imports ``target`` at module level (not inside a function)."""
    path = mods[name]
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.level:
            anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
            base = ".".join(anchor + ([node.module] if node.module else []))
            if target == base or target in {f"{base}.{a.name}" for a in node.names}:
                return True
    return False


def test_every_internal_name_is_defined_and_used_by_fitting():
    # The surface names what fitting needs, no more: each entry resolves to its module's
    # object, and fitting imports each (a stale entry is a dead promise).
    import ehdjax.internal as internal

    imported = set()
    for path in _modules("fitting").values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "ehdjax.internal":
                imported.update(alias.name for alias in node.names)
    for name in internal.__all__:
        assert getattr(internal, name) is not None, name
    assert sorted(set(internal.__all__) - imported) == [], "not imported by fitting"
