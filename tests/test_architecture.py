"""The layers of ehdjax and of fitting (docs/architecture.md): every import points down,
none in a circle, no private name reaches across subpackages, ``fitting`` uses only
``ehdjax``'s public API and ``ehdjax.internal``, and modules and functions stay short.

Static: the imports are read from the source (function-level ones included), nothing is
imported, so this runs in a fraction of a second.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Lowest first: a module may import from its own layer and from those before it.
LAYERS = {
    "ehdjax": ("_physics", "_numerics", "_experiment", "_commands"),
    "fitting": ("_residuals", "_statistics", "_procedure", "_output", "_maps"),
}
# The packages' public faces sit on top of every layer.
TOP = {"ehdjax": ("__init__", "internal", "cli", "observables", "_lazy"),
       "fitting": ("__init__", "cli", "map_cli", "example")}
# Lengths past which a module or a function is to be split (lines, ast's span).
MAX_MODULE_LINES = {"fitting": 500}
MAX_FUNCTION_LINES = 80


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
    """The index of a module's layer in its package (None: a public face on top)."""
    parts = module.split(".")
    layers = LAYERS[parts[0]]
    if len(parts) > 1 and parts[1] in layers:
        return layers.index(parts[1])
    return None


def _graph(package: str = "ehdjax"):
    mods = _modules(package)
    return mods, {name: {m for m in _imports(name, path) if m in mods and m != name}
                  for name, path in mods.items()}


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_every_import_of_a_layer_points_down(package):
    mods, graph = _graph(package)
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


def test_every_module_is_in_a_layer_or_on_top():
    # A module outside every layer would escape the direction test.
    stray = [name for package in LAYERS for name in _modules(package)
             if "." in name and _layer(name) is None
             and name.split(".")[1] not in TOP[package]]
    assert not stray, "modules in no layer: " + ", ".join(stray)


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_no_import_cycle(package):
    mods, graph = _graph(package)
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


def _private_imports_across(package: str) -> list[str]:
    """``from X import _name`` where X lies in another subpackage (or top module) than
    the importing module: a private name is its own subpackage's business."""
    found = []
    for name, path in _modules(package).items():
        home = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = node.module or ""
            if node.level:
                anchor = home.split(".")[:len(home.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if not base.startswith(package) or _subpackage(base) == _subpackage(name):
                continue
            found += [f"{name} <- {base}.{a.name}" for a in node.names
                      if a.name.startswith("_")]
    return found


def _subpackage(module: str) -> str:
    """A module's subpackage (``fitting._procedure``), or the package for a top module."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 2 or parts[-1] in LAYERS[parts[0]] else parts[0]


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_no_private_name_is_imported_across_subpackages(package):
    found = _private_imports_across(package)
    assert not found, "private names imported across subpackages: " + ", ".join(found)


def _lengths(package: str):
    """(module, lines) of every module and (module.function, lines) of every function."""
    modules, functions = [], []
    for name, path in _modules(package).items():
        text = path.read_text()
        modules.append((name, len(text.splitlines())))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                functions.append((f"{name}.{node.name}", node.end_lineno - node.lineno + 1))
    return modules, functions


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_modules_and_functions_stay_short(package):
    modules, functions = _lengths(package)
    limit = MAX_MODULE_LINES.get(package)
    long_modules = [f"{m} ({n})" for m, n in modules if limit and n > limit]
    long_functions = [f"{f} ({n})" for f, n in functions if n > MAX_FUNCTION_LINES]
    assert not long_modules, f"modules over {limit} lines: " + ", ".join(long_modules)
    assert not long_functions, (f"functions over {MAX_FUNCTION_LINES} lines: "
                                + ", ".join(long_functions))


def test_the_checks_see_a_private_import_and_a_long_function(tmp_path, monkeypatch):
    # The checks themselves must be able to fail: a fitting module that takes a private
    # name from another subpackage, and a function of 81 lines.
    package = tmp_path / "fitting"
    (package / "_procedure").mkdir(parents=True)
    (package / "_output").mkdir()
    for folder in (package, package / "_procedure", package / "_output"):
        (folder / "__init__.py").write_text("")
    (package / "_procedure" / "summary.py").write_text("def _misfit():\n    pass\n")
    body = "".join("    x = 1\n" for _ in range(80))
    (package / "_output" / "report.py").write_text(
        "from .._procedure.summary import _misfit\n\n\ndef f():\n" + body)
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    assert _private_imports_across("fitting") == [
        "fitting._output.report <- fitting._procedure.summary._misfit"]
    _, functions = _lengths("fitting")
    assert ("fitting._output.report.f", 81) in functions


def test_the_layer_test_sees_an_upward_import(tmp_path):
    # The check itself must be able to fail: a physics module importing the numerics.
    path = tmp_path / "films.py"
    path.write_text("from .._numerics.linalg import LUFactors\n")
    targets = _imports("ehdjax._physics.films", path)
    assert "ehdjax._numerics.linalg" in targets
    assert _layer("ehdjax._numerics.linalg") > _layer("ehdjax._physics.films")
    assert _layer("fitting._maps.fit_map") > _layer("fitting._procedure.fit")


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
        if _layer(name) != LAYERS["ehdjax"].index("_experiment"):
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
