"""Packaging: the wheel holds exactly the package folders of the tree under one ``vrfighter``
namespace, and installed from that wheel outside the checkout the program starts.

The wheel is built once per test session (``pip wheel --no-deps``, with pip's build isolation, as a
user would). The installed copy gets no dependencies of its own: the test venv's site-packages is
put on its ``PYTHONPATH`` (``.pth`` files are not read from there, so the editable install of the
checkout stays invisible), and it runs from a folder outside the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: The top-level folders of the repository that install as ``vrfighter.<folder>``.
PACKAGE_FOLDERS = ("bench", "calibration", "drivers", "geom", "motion", "rig", "runtime", "sim")


def _tree_files() -> set[str]:
    """Every file the wheel must hold, as ``vrfighter/...`` paths: all files under the package
    folders (sources and their data) and the ``vrfighter/`` folder itself, caches left out."""
    files = set()
    for top in ("vrfighter",) + PACKAGE_FOLDERS:
        root = REPO / top
        if not root.is_dir():
            continue
        for path in root.rglob("*"):
            rel = path.relative_to(root)
            if path.is_file() and "__pycache__" not in rel.parts and path.suffix not in (".pyc", ".npz"):
                prefix = "vrfighter" if top == "vrfighter" else f"vrfighter/{top}"
                files.add(f"{prefix}/{rel.as_posix()}")
    return files


#: What a clean clone does not have: build products and local state a checkout collects.
NOT_IN_A_CLONE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
                                        ".hypothesis", "vrfighter-logs", "*.npz")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of the tree as a clean clone has it (setuptools builds in the
    source folder, and a stale ``build/`` would otherwise leak removed modules into the wheel)."""
    source = tmp_path_factory.mktemp("src") / "vrfighter"
    shutil.copytree(REPO, source, ignore=NOT_IN_A_CLONE)
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(source), "-w", str(out)],
                          capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 and "Could not find a version" in proc.stderr:
        pytest.skip(f"no build backend reachable: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    (found,) = out.glob("vrfighter-*.whl")
    return found


def test_every_package_folder_is_in_the_wheel_and_nothing_else(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    dist_info = {t for t in top if t.endswith(".dist-info")}
    assert top - dist_info == {"vrfighter"} and len(dist_info) == 1
    packaged = {n for n in names if not n.split("/")[0].endswith(".dist-info")}
    tree = _tree_files()
    assert tree - packaged == set(), "left out of the wheel (add the package to pyproject.toml)"
    assert packaged - tree == set()
    # every folder holding Python sources is a package (an __init__.py), so none is importable only
    # from the checkout
    for name in packaged:
        if name.endswith(".py"):
            assert f"{name.rsplit('/', 1)[0]}/__init__.py" in packaged, name


def test_the_installed_wheel_runs_outside_the_checkout(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    target = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    with zipfile.ZipFile(wheel) as zf:  # a wheel install is an unzip into site-packages
        zf.extractall(target)
    deps = sysconfig.get_paths()["purelib"]
    env = {**os.environ, "PYTHONPATH": deps, "VRFIGHTER_DATA": str(tmp_path / "no-data")}
    outside = tmp_path / "elsewhere"
    outside.mkdir()

    def run(*argv):
        return subprocess.run([str(py), *argv], cwd=outside, env=env, capture_output=True, text=True, timeout=120)

    import vrfighter

    version = run("-m", "vrfighter", "--version")
    assert version.returncode == 0 and version.stdout.strip() == f"vrfighter {vrfighter.__version__}"
    where = run("-c", "import vrfighter.motion, vrfighter.runtime.render as r; print(r.__file__)")
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(target), "imported from the checkout, not the wheel"
    chars = run("-m", "vrfighter", "characters", "--json")
    assert chars.returncode == 0, chars.stderr
    assert {"child", "man", "tall"} <= {c["name"] for c in json.loads(chars.stdout)}
    helped = run("-m", "vrfighter", "rig", "--help")
    assert helped.returncode == 0 and "Traceback" not in helped.stderr
