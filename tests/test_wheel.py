"""The built wheel carries the kernels and the schema, and runs a scene from anywhere."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from conftest import REPO, SYSTEMS


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    if shutil.which("git") is None and not (REPO / "pyproject.toml").exists():
        pytest.skip("no source tree to build from")
    out = tmp_path_factory.mktemp("wheel")
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(REPO)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    (built,) = out.glob("particles-*.whl")
    return built


def test_wheel_contains_kernels_and_schema(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    kernels = {p.relative_to(REPO).as_posix() for p in (REPO / "kernels").rglob("*")
               if p.is_file()}
    for name in kernels:
        assert f"particles/{name}" in names
    assert "particles/scene/psys.schema.json" in names
    scenes = {p.name for p in SYSTEMS.glob("*.psys")}
    assert scenes and all(f"particles/systems/{name}" in names for name in scenes)


def test_installed_wheel_runs_a_scene_outside_the_repository(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, timeout=300)
    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copy(SYSTEMS / "figure-2.psys", work / "scene.psys")
    env = os.environ | {"PYTHONPATH": str(site)}
    code = ("import particles, sys; print(particles.__file__); "
            "from particles.cli import main; sys.exit(main(sys.argv[1:]))")
    result = subprocess.run(
        [sys.executable, "-c", code, "run", "scene.psys", "--frames", "3", "-o", "frames", "-q"],
        cwd=work, env=env, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[0].startswith(str(site)), "the wheel's copy must run"
    assert sorted(p.name for p in (work / "frames").iterdir()) == [
        ".particles-sim.checkpoint.npz", "frame_0001.png", "frame_0002.png", "frame_0003.png"]


def test_installed_tools_find_the_shipped_scenes_from_any_folder(wheel, tmp_path):
    """bench and accuracy read the example scenes from the package, not from ./systems."""
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(site), str(wheel)], check=True, timeout=300)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = os.environ | {"PYTHONPATH": str(site)}
    code = ("import sys; from particles.cli import main; "
            "sys.exit(main(['bench', '--quick', '--no-c', '--no-numpy', '--no-png']))")
    result = subprocess.run([sys.executable, "-c", code], cwd=work, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    assert "| two-forces |" in result.stdout
