"""Imports flow one way, as docs/architecture.md draws them.

``sim → firmware_model → dsp``, ``firmware_model → hdl`` (the register map and the word formats
only), ``hdl`` and ``dsp`` import nothing else of the project, and ``common`` is a leaf every layer
may import. Every ``import`` in every module of every layer is read with :mod:`ast`, including
imports inside functions (the CLI and the backends import lazily) and constant
``importlib.import_module("deltaservo....")`` calls; the files come from the package-dir table in
pyproject.toml, so a new layer without a rule here fails.
"""

from __future__ import annotations

import ast
import pathlib
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: layer -> the layers its modules may import (besides itself)
MAY_IMPORT = {
    "sim": {"firmware_model", "dsp", "hdl", "common"},
    "firmware_model": {"dsp", "hdl", "common"},
    "dsp": {"common"},
    "hdl": {"common"},
    "common": set(),
}
#: the only hdl modules firmware_model may import: the register map and the word formats
HDL_FOR_FIRMWARE = {"deltaservo.hdl.regmap", "deltaservo.hdl.formats"}


def package_dirs() -> dict[str, pathlib.Path]:
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    return {name: ROOT / folder for name, folder in table.items()}


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "deltaservo" else None


def imported_modules(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module name) of every project import in ``source``, wherever it sits.

    ``from deltaservo.hdl import regmap`` yields ``deltaservo.hdl.regmap``: the imported name is
    taken as a submodule (a name that is not one only makes the check stricter, never looser).
    """
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            found += [
                (node.lineno, f"{base}.{alias.name}" if alias.name != "*" else base) for alias in node.names
            ]
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value))
    return [(line, name) for line, name in found if name == "deltaservo" or name.startswith("deltaservo.")]


def violations(source: str, module: str, is_package: bool = False, where: str = "") -> list[str]:
    """One line per import of ``module`` that the graph forbids, each starting ``where:line``."""
    layer = layer_of(module)
    where = where or module
    out = []
    for line, target in imported_modules(source, module, is_package):
        target_layer = layer_of(target)
        if target_layer == layer:
            continue
        if target_layer is None:
            out.append(f"{where}:{line} imports {target} (the whole namespace)")
        elif target_layer not in MAY_IMPORT.get(layer or "", set()):
            out.append(f"{where}:{line} imports {target}: {layer} may not import {target_layer}")
        elif (
            layer == "firmware_model"
            and target_layer == "hdl"
            and not any(target == m or target.startswith(m + ".") for m in HDL_FOR_FIRMWARE)
        ):
            out.append(
                f"{where}:{line} imports {target}: firmware_model takes only "
                f"{' and '.join(sorted(HDL_FOR_FIRMWARE))} from hdl"
            )
    return out


def project_modules():
    """(module name, file, is a package) of every module of every installed package.

    Each package-dir entry contributes the modules directly in its folder; its sub-packages have
    entries of their own (tests/test_packaging.py fails on a package folder that is not listed).
    """
    for name, folder in package_dirs().items():
        for path in sorted(folder.glob("*.py")):
            is_package = path.stem == "__init__"
            yield (name if is_package else f"{name}.{path.stem}"), path, is_package


def test_every_installed_layer_has_a_rule():
    layers = {layer_of(name) for name in package_dirs()}
    assert layers <= set(MAY_IMPORT), f"layers without a rule in MAY_IMPORT: {layers - set(MAY_IMPORT)}"


def test_the_walk_sees_every_layer_of_the_graph_with_modules():
    seen = {layer_of(module) for module, _, _ in project_modules()}
    assert {"sim", "firmware_model", "dsp", "hdl"} <= seen


def test_imports_follow_the_layer_graph():
    found = []
    for module, path, is_package in project_modules():
        found += violations(path.read_text(), module, is_package, str(path.relative_to(ROOT)))
    assert not found, "imports against docs/architecture.md's graph:\n" + "\n".join(found)


# The checker itself, on small sources: each forbidden shape is caught, each allowed one is not.
@pytest.mark.parametrize(
    "source",
    [
        "from deltaservo.sim import params\n",
        "import deltaservo.sim.params\n",
        "def f():\n    from deltaservo.firmware_model import bus\n",
        "import importlib\nimportlib.import_module('deltaservo.sim.cli')\n",
        "from deltaservo import sim\n",
        "from ..sim import params\n",
    ],
)
def test_a_dsp_module_importing_upwards_is_reported(source):
    assert violations(source, "deltaservo.dsp.pid"), source


@pytest.mark.parametrize(
    "source",
    [
        "from deltaservo.dsp.fixed import SQ\n",
        "from deltaservo.common import checks\n",
        "from . import fixed\n",
        "import numpy as np\n",
    ],
)
def test_a_dsp_module_importing_itself_common_or_third_party_passes(source):
    assert violations(source, "deltaservo.dsp.pid") == []


def test_firmware_model_takes_only_the_register_map_and_formats_from_hdl():
    bus = "deltaservo.firmware_model.bus"
    assert violations("from deltaservo.hdl.regmap import RegisterMap\n", bus) == []
    assert violations("from deltaservo.hdl import formats\n", bus) == []
    assert violations("from deltaservo.hdl.model import ServoCoreModel\n", bus)


def test_common_imports_nothing_of_the_project():
    assert violations("from deltaservo.hdl.formats import POSITION_BITS\n", "deltaservo.common.checks")
    assert violations("from deltaservo.common.numbers import as_int\n", "deltaservo.common.checks") == []
