"""Blender (its USD importer, through a Python with ``bpy``) reads the USD point cache:
scripts/blender_usd_check.py, run when ``BLENDER_PYTHON`` names such a Python
(``python3.11 -m venv V && V/bin/pip install bpy``; CI runs the script itself)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pxr")
BLENDER_PYTHON = os.environ.get("BLENDER_PYTHON")
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "blender_usd_check.py"


@pytest.mark.skipif(not BLENDER_PYTHON, reason="BLENDER_PYTHON names no Python with bpy")
def test_blender_imports_the_usd_cache_with_its_colours(tmp_path):
    result = subprocess.run([sys.executable, str(SCRIPT), "--blender-python",
                             BLENDER_PYTHON, "--frames", "6", "--keep", str(tmp_path)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "MISMATCH" not in result.stdout
    assert "displayColor RGB = primvars:displayColor" in result.stdout
