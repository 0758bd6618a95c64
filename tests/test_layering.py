"""The package's layers: the library never imports the application layer or
matplotlib, each package imports only the layers beneath it, and no module imports
a private name (or a private module) of another package."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "contforce"

#: Each package and the contforce packages it may import (besides itself).
LAYERS = {
    "core": set(),
    "numerics": {"core"},
    "planar": {"core", "numerics"},
    "spatial": {"core", "numerics"},
    "estimation": {"core"},
    "analysis": {"core", "estimation"},
    "simulation": {"core", "estimation"},
    "calibration": {"core"},
    "plot": {"core", "numerics", "planar", "spatial", "analysis", "simulation"},
    "apps": {"core", "numerics", "planar", "spatial", "estimation", "analysis", "simulation", "calibration", "plot",
             "apps"},
}


def _modules():
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        yield path, parts[:-1] if parts[-1] == "__init__" else parts, parts[-1] == "__init__"


def _imports(path, name, is_package):
    """`(target module parts, imported names, line)` of every contforce import."""
    tree = ast.parse(path.read_text())
    package = name if is_package else name[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = (*base, *(node.module.split(".") if node.module else ()))
            elif node.module and node.module.split(".")[0] == "contforce":
                target = tuple(node.module.split("."))
            else:
                continue
            yield target, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "contforce":
                    yield tuple(alias.name.split(".")), [], node.lineno


def _layer(parts):
    return parts[1] if len(parts) > 1 else None


def test_each_package_imports_only_the_layers_beneath_it():
    bad = []
    for path, name, is_package in _modules():
        layer = _layer(name)
        if layer is None:
            continue  # contforce/__init__.py re-exports the library
        for target, names, line in _imports(path, name, is_package):
            if len(target) == 1:  # `from contforce import x` / `from .. import x`
                targets = {n for n in names}
            else:
                targets = {target[1]}
            for t in targets - {layer}:
                if t in LAYERS and t not in LAYERS[layer]:
                    bad.append(f"{path.relative_to(ROOT)}:{line} ({layer}) imports {t}")
    assert not bad, "\n".join(bad)


def test_no_module_imports_a_private_name_of_another_package():
    bad = []
    for path, name, is_package in _modules():
        layer = _layer(name)
        for target, names, line in _imports(path, name, is_package):
            if len(target) < 2 or target[1] == layer:
                continue
            private_module = any(p.startswith("_") for p in target[2:])
            private_names = [n for n in names if n.startswith("_")]
            if private_module or private_names:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {'.'.join(target)} {private_names or ''}")
    assert not bad, "\n".join(bad)


def test_import_contforce_loads_neither_apps_nor_matplotlib():
    code = ("import sys, contforce; "
            "print(sorted(m for m in sys.modules if m.startswith(('contforce.apps', 'matplotlib'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("package", sorted(set(LAYERS) - {"plot"}))
def test_every_layer_is_a_package(package):
    assert (ROOT / package / "__init__.py").exists()
