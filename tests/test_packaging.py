"""The distribution installs as one namespace, ``deltaservo.*``, and nothing else."""

import pathlib
import shutil
import subprocess
import sys
import sysconfig
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYERS = ["common", "hdl", "dsp", "firmware_model", "sim"]


def _source_packages():
    """Every folder with an __init__.py under the four layer folders, as dotted names."""
    names = []
    for layer in LAYERS:
        for init in sorted((ROOT / layer).rglob("__init__.py")):
            rel = init.parent.relative_to(ROOT).parts
            names.append(".".join(("deltaservo",) + rel))
    return names


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    # Build from a copy of the project files: setuptools writes build/ and *.egg-info next to the
    # sources, and two workers building in the checkout at once trip over each other.
    src = tmp_path_factory.mktemp("src")
    for name in ["pyproject.toml", "README.md", *LAYERS]:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("wheel")
    result = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out), str(src)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    (path,) = out.glob("deltaservo-*.whl")
    return path


@pytest.mark.slow
@pytest.mark.xdist_group("packaging")
def test_wheel_holds_only_the_deltaservo_namespace(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"deltaservo"}
    packaged = {n.rsplit("/", 1)[0].replace("/", ".") for n in names if n.endswith("/__init__.py")}
    assert packaged == set(_source_packages()), "pyproject's package list and the folders differ"


@pytest.mark.slow
@pytest.mark.xdist_group("packaging")
def test_wheel_installed_in_fresh_venv_imports_every_subpackage(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # The wheel goes into the fresh venv on its own; the dependencies are borrowed from the
    # development venv through a .pth line (which does not pull in its editable finder).
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-index",
            "--quiet",
            "--target",
            site,
            str(wheel),
        ],
        check=True,
    )
    (pathlib.Path(site) / "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    code = (
        "import importlib, sys\n"
        f"for name in {_source_packages()!r}:\n"
        "    mod = importlib.import_module(name)\n"
        f"    assert mod.__file__.startswith({site!r}), (name, mod.__file__)\n"
        "print('ok')\n"
    )
    result = subprocess.run([str(py), "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
