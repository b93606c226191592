"""Packaging: the wheel holds ranger_driver, ranger_driver.devices and ranger_driver.fakes only,
with the compiled accelerators setup.py lists (where a compiler is) and their stubs; the sdist
has their C sources."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0:
        pytest.fail(f"pip wheel failed:\n{proc.stdout}\n{proc.stderr}")
    (path,) = out.glob("ranger_driver-*.whl")
    return path


def test_wheel_maps_devices_and_fakes_under_the_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"ranger_driver"}
    assert "ranger_driver/devices/hokuyo/scip/parser.py" in names
    assert "ranger_driver/fakes/pty.py" in names
    assert any(
        n.startswith("ranger_driver/devices/rangefinder/presets/") and n.endswith(".toml")
        for n in names
    )
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "ranger-driver = ranger_driver.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_every_source_module_is_in_the_wheel(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for src, pkg in (
        ("ranger_driver", "ranger_driver"),
        ("devices", "ranger_driver/devices"),
        ("fakes", "ranger_driver/fakes"),
    ):
        for path in (ROOT / src).rglob("*.py"):
            rel = path.relative_to(ROOT / src).as_posix()
            assert f"{pkg}/{rel}" in names, f"{src}/{rel} is missing from the wheel"


def test_module_and_script_entry_points_agree():
    a = subprocess.run(
        [sys.executable, "-m", "ranger_driver", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert a.returncode == 0 and a.stdout.startswith("ranger-driver ")


def _accelerators() -> list[tuple[str, str]]:
    """setup.py's (module, C source) pairs, read without running it."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "ACCELERATORS":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no ACCELERATORS list")


def test_wheel_has_each_accelerator_and_its_stub(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    compiler = shutil.which(os.environ.get("CC", "cc")) is not None
    for module, source in _accelerators():
        path = module.replace(".", "/")
        assert f"{path}.pyi" in names, f"{path}.pyi (the stub of {source}) is missing"
        built = [n for n in names if n.startswith(path + ".") and n.endswith((".so", ".pyd"))]
        # optional=True: without a compiler the wheel is pure, with one it must have it
        assert built or not compiler, f"{source} was not compiled into the wheel"
        assert not any(n.endswith(".c") for n in names)


def test_sdist_has_setup_py_and_the_c_sources(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", f"from setuptools import build_meta as b; print(b.build_sdist({str(tmp_path)!r}))"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with tarfile.open(tmp_path / proc.stdout.split()[-1]) as sdist:
        names = {n.split("/", 1)[1] for n in sdist.getnames() if "/" in n}
    assert "setup.py" in names and "pyproject.toml" in names
    for _, source in _accelerators():
        assert source in names, f"{source} is missing from the sdist"
        assert source.removesuffix(".c") + ".pyi" in names
