"""The package layout of costmodel/ and planner/ (issue 12): core and io load no torch, each package
imports only the layers below it, the two cores share one grid geometry (`planner.geometry`, the
one planner module costmodel's layers may import; planner imports nothing of costmodel), and
`costmodel` and `planner` keep their public names."""

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import costmodel
import planner

PACKAGE = Path(costmodel.__file__).resolve().parent
PLANNER = Path(planner.__file__).resolve().parent
LAYERS = {
    'core': ['core'],
    'io': ['core', 'io'],
    'model': ['core', 'io', 'model'],
    'learn': ['core', 'io', 'learn', 'model'],
}


def modules_of(package: str) -> list[str]:
    """Every module of costmodel.<package>, by dotted name."""
    path = PACKAGE / package
    return [f"costmodel.{package}"] + [f"costmodel.{package}.{info.name}"
                                       for info in pkgutil.walk_packages([str(path)], prefix="")]


def test_core_and_io_import_without_torch():
    names = modules_of("core") + modules_of("io")
    code = ("import importlib, json, sys\n"
            f"for name in {names!r}: importlib.import_module(name)\n"
            "print(json.dumps(sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.'))))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(done.stdout) == [], "costmodel.core / costmodel.io imported torch"
    assert len(names) > 10


def top_level_imports(path: Path) -> set[str]:
    """The costmodel sub-packages a module imports at module level (not inside functions)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = set()
    for node in tree.body:
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "costmodel" and len(parts) > 1:
                found.add(parts[1])
    return found


def test_each_package_imports_only_the_layers_below():
    wrong = {}
    for package, allowed in LAYERS.items():
        for path in sorted((PACKAGE / package).rglob("*.py")):
            # names imported from `costmodel` itself that are not sub-packages are its public API
            outside = {name for name in top_level_imports(path) - set(allowed) if (PACKAGE / name).is_dir()}
            if outside:
                wrong[str(path.relative_to(PACKAGE))] = sorted(outside)
    assert wrong == {}


def test_every_package_says_what_it_is_for():
    for package in LAYERS:
        init = PACKAGE / package / "__init__.py"
        assert ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))


def test_public_names_still_resolve():
    for name in costmodel.__all__:
        assert getattr(costmodel, name) is not None
    assert callable(costmodel.train) and callable(costmodel.transfer) and callable(costmodel.load_model)


def all_imports(path: Path) -> set[str]:
    """Every module a file imports, at module level or inside functions (absolute imports)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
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
    numpy_only = ["planner", "planner.errors", "planner.geometry", "planner.headings", "planner.objectives"]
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
