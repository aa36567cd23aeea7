"""The package layout of costmodel/ and planner/ (issues 12 and 24): costmodel's packages form one
order, ``core → io, ros → model → learn → sim, datasets, render → experiments``, and no import
statement anywhere — at module level or inside a function — runs against it; no module imports
itself back through others (no import circles); io reaches ROS shapes (``ros``) only through its
map importer; core, io and ros load no torch; the two cores share
one grid geometry (`planner.geometry`, the one planner module costmodel's layers may import;
planner imports nothing of costmodel); `costmodel` and `planner` keep their public names."""

import ast
import functools
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import costmodel
import planner

PACKAGE = Path(costmodel.__file__).resolve().parent
PLANNER = Path(planner.__file__).resolve().parent
# costmodel's layers, lowest first: a module may import its own layer and the ones before it
ORDER = (("core",), ("io", "ros"), ("model",), ("learn",), ("sim", "datasets", "render"), ("experiments",))
RANK = {part: rank for rank, parts in enumerate(ORDER) for part in parts}
FACADE = "costmodel"   # costmodel/__init__.py: the public names, imported lazily (it is above every layer)


def module_name(path: Path, root: Path = PACKAGE) -> str:
    """The dotted name of a source file of the package at ``root``."""
    parts = (root.name, *path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules(root: Path = PACKAGE) -> dict[str, Path]:
    return {module_name(path, root): path for path in sorted(root.rglob("*.py"))}


@functools.lru_cache(maxsize=None)
def import_statements(path: Path) -> tuple[ast.Import | ast.ImportFrom, ...]:
    """The import statements of a file at any depth, parsed once for the session's checks (each
    walks every module of the package: 1.5 s of the fast tier when each parsed them again)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return tuple(node for node in ast.walk(tree) if isinstance(node, ast.Import | ast.ImportFrom))


def imported_modules(path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of ``modules`` a file imports, by any import statement at any depth: for
    ``from a.b import c``, ``a.b.c`` when it is a module, else ``a.b`` (relative imports
    resolved against the file's package)."""
    name = module_name(path, next(p for p in path.parents if p.name == "costmodel"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in import_statements(path):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[:len(package.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
        else:
            targets = [alias.name for alias in node.names]
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def layer_of(module: str) -> str | None:
    """The layer of a costmodel module (``costmodel.model.dense`` → ``model``); None for the facade."""
    parts = module.split(".")
    return None if len(parts) == 1 else parts[1]


def layer_violations(root: Path = PACKAGE) -> dict[str, list[str]]:
    """Every costmodel module importing one of a later layer (or the facade), by module."""
    modules = package_modules(root)
    wrong = {}
    for name, path in modules.items():
        if name == FACADE:
            continue
        rank = RANK[layer_of(name)]
        against = sorted(target for target in imported_modules(path, modules)
                         if target == FACADE or RANK[layer_of(target)] > rank)
        if against:
            wrong[name] = against
    return wrong


def import_circles(root: Path = PACKAGE) -> list[list[str]]:
    """The strongly connected components of more than one module of costmodel's import graph
    (every import statement at any depth), each sorted (Tarjan's algorithm)."""
    modules = package_modules(root)
    edges = {name: sorted(imported_modules(path, modules)) for name, path in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in edges[node]:
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(modules)))
    for name in edges:
        if name not in index:
            visit(name)
    return sorted(circles)


def test_every_layer_is_in_the_order():
    assert {layer_of(name) for name in package_modules()} - {None} == set(RANK)


def test_no_import_runs_against_the_order_at_any_depth():
    assert layer_violations() == {}


def test_no_import_circles():
    assert import_circles() == []


def test_the_layout_checks_find_what_they_look_for(tmp_path):
    root = tmp_path / "costmodel"
    for layer in ("core", "model"):
        (root / layer).mkdir(parents=True)
        (root / layer / "__init__.py").write_text('"""x"""\n')
    (root / "__init__.py").write_text('"""facade"""\n')
    (root / "core" / "low.py").write_text("def f():\n    from costmodel.model.high import g\n    return g\n")
    (root / "model" / "high.py").write_text("from costmodel.core import low\n\ndef g():\n    return low\n")
    assert layer_violations(root) == {"costmodel.core.low": ["costmodel.model.high"]}
    assert import_circles(root) == [["costmodel.core.low", "costmodel.model.high"]]


def test_io_reaches_ros_only_through_its_map_importer():
    # ros shares io's layer (it bins clouds with io's binning; io's importer reads grid_map sources
    # through it); the rest of io stays free of ROS shapes, as grid_map_core is of ROS
    modules = package_modules()
    reaching = {name for name, path in modules.items() if layer_of(name) == "io"
                and any(layer_of(target) == "ros" for target in imported_modules(path, modules))}
    assert reaching == {"costmodel.io.importers"}


def modules_of(package: str) -> list[str]:
    """Every module of costmodel.<package>, by dotted name."""
    path = PACKAGE / package
    return [f"costmodel.{package}"] + [f"costmodel.{package}.{info.name}"
                                       for info in pkgutil.walk_packages([str(path)], prefix="")]


def test_core_io_and_ros_import_on_their_own_without_torch():
    # each module imported first, no costmodel module loaded before it: no import order that happens
    # to work can hide a package left half-loaded by its __init__ (io.importers and ros share a layer)
    names = modules_of("core") + modules_of("io") + modules_of("ros")
    code = ("import importlib, json, sys\n"
            f"for name in {names!r}:\n"
            "    for loaded in [m for m in sys.modules if m.split('.')[0] == 'costmodel']: del sys.modules[loaded]\n"
            "    importlib.import_module(name)\n"
            "print(json.dumps(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.'))))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout) == [], "costmodel.core / costmodel.io / costmodel.ros imported torch"
    assert len(names) > 10


def test_reading_a_robot_profile_loads_no_torch():
    code = ("import json, sys\n"
            "from costmodel.io.profiles import profile_from_dict\n"
            "profile = profile_from_dict('rover', {'channels': ['elevation'], 'cost_methods': ['velocity'],"
            " 'footprint': [0.5, 0.4]})\n"
            "print(json.dumps([profile.window, 'torch' in sys.modules]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == [7, False]


def test_every_package_says_what_it_is_for():
    for package in (*RANK.keys() - {"render"},):
        init = PACKAGE / package / "__init__.py"
        assert ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))), package


def test_public_names_still_resolve():
    for name in costmodel.__all__:
        assert getattr(costmodel, name) is not None
    assert callable(costmodel.train) and callable(costmodel.transfer) and callable(costmodel.load_model)


def all_imports(path: Path) -> set[str]:
    """Every module a file imports, at module level or inside functions (absolute imports)."""
    found = set()
    for node in import_statements(path):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def test_costmodel_takes_only_the_grid_geometry_from_planner():
    # the experiments sit above the cores and may plan (planner's public API); nothing below them
    # may, beyond the one geometry both cores share
    wrong = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE).parts[0] == "experiments":
            continue
        taken = {name for name in all_imports(path) if name.split(".")[0] == "planner"}
        if taken - {"planner.geometry"}:
            wrong[str(path.relative_to(PACKAGE))] = sorted(taken)
    assert wrong == {}


def test_planner_imports_nothing_of_costmodel_nor_the_app():
    wrong = {}
    for path in sorted(PLANNER.rglob("*.py")):
        taken = {name.split(".")[0] for name in all_imports(path)} & {"costmodel", "app", "torch", "h5py"}
        if taken:
            wrong[str(path.relative_to(PLANNER))] = sorted(taken)
    assert wrong == {}


def test_the_grid_geometry_loads_no_search_code():
    heavy = "('numba', 'torch', 'h5py', 'ompl')"
    code = ("import json, sys\n"
            "import planner.geometry\n"
            f"alone = sorted(m for m in sys.modules if m.split('.')[0] in {heavy} or m.startswith('planner'))\n"
            "import costmodel.core.terrain_map\n"
            "print(json.dumps([alone, sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'planner'))]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    alone, with_maps = json.loads(done.stdout)
    assert alone == ["planner", "planner.errors", "planner.geometry"]
    assert with_maps == alone, "a terrain map loaded planner's search code"


def test_planner_public_names_still_resolve():
    for name in planner.__all__:
        assert getattr(planner, name) is not None
    from planner.world import GridGeometry

    assert GridGeometry is planner.GridGeometry


def test_terrex_help_loads_no_search_code():
    # `terrex --help` builds every command's parser: `terrex plan`'s (its --objective choices from
    # planner.objectives) must load neither numba nor planner's search; the whole parser must
    # load nothing of planner beyond the numpy-only modules
    numpy_only = ["planner", "planner.errors", "planner.geometry", "planner.headings", "planner.objectives",
                  "planner.options"]
    code = ("import argparse, json, sys\n"
            "import app.cli.plan_cmd\n"
            "app.cli.plan_cmd.register(argparse.ArgumentParser().add_subparsers())\n"
            "plan = sorted(m for m in sys.modules if m.split('.')[0] == 'numba' or m.startswith('planner'))\n"
            "import app.cli.main\n"
            "app.cli.main.build_parser()\n"
            "print(json.dumps([plan, sorted(m for m in sys.modules if m.startswith('planner'))]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    plan, everything = json.loads(done.stdout)
    assert plan == numpy_only, "terrex plan's parser loaded numba or planner's search"
    assert everything == numpy_only, "terrex --help loaded planner's search"
