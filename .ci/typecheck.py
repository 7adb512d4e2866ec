"""Run mypy on the ``deltaservo.*`` packages of the working tree (``make lint``).

The distribution maps ``deltaservo.hdl`` to ``hdl/`` and so on (``[tool.setuptools.package-dir]``);
the editable install resolves that with an import hook mypy cannot follow. This writes
``build/typecheck/deltaservo/<layer>`` as symbolic links to the folders, from the same table, so
``mypy_path = "build/typecheck"`` (``[tool.mypy]``) finds every ``deltaservo.*`` module, runs mypy
with the packages and options of ``[tool.mypy]`` plus any arguments given, and prints its report
with the source paths (``hdl/model.py``, not ``build/typecheck/deltaservo/hdl/model.py``).
Exit status: mypy's (0 clean, 1 findings, 2 usage error).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
TREE = ROOT / "build" / "typecheck"


def lay_out() -> dict[str, str]:
    """Write the link tree; return {prefix as mypy prints it: source folder prefix}."""
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    if TREE.exists():
        shutil.rmtree(TREE)
    linked: dict[str, pathlib.Path] = {}
    prefixes: dict[str, str] = {}
    for name in sorted(table, key=lambda n: n.count(".")):
        folder = ROOT / table[name]
        parent, _, leaf = name.rpartition(".")
        if parent in linked and linked[parent] / leaf == folder:
            linked[name] = folder  # already inside its parent's link
            continue
        if parent != "deltaservo":  # a sub-package elsewhere than in its parent's folder
            raise SystemExit(f"typecheck: cannot lay out {name} = {table[name]!r} (outside its parent)")
        link = TREE.joinpath(*name.split("."))
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(folder, target_is_directory=True)
        linked[name] = folder
        shown = link.relative_to(ROOT).as_posix() + "/"
        prefixes[shown] = table[name].rstrip("/") + "/"
    return prefixes


def _source_paths(report: str, prefixes: dict[str, str]) -> str:
    for shown, source in prefixes.items():
        report = report.replace(shown, source)
    return report


def main(argv: list[str]) -> int:
    os.chdir(ROOT)  # mypy reads [tool.mypy] and resolves mypy_path from the working directory
    prefixes = lay_out()
    from mypy import api

    stdout, stderr, status = api.run(argv)
    for report, stream in ((stdout, sys.stdout), (stderr, sys.stderr)):
        stream.write(_source_paths(report, prefixes))
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
