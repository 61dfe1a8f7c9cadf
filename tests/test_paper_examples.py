"""Every paper example runs headless with a short --duration and writes its figure."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "examples" / "paper").glob("*.py") if not p.name.startswith("_"))
EXPECTED = {
    "landing",
    "poincare_half_plane",
    "strip",
    "square",
    "disk_obstacle",
    "disk_bouncing",
    "poc_case_a",
    "poc_case_b",
    "poc_energy_level",
}


def test_every_result_has_a_script():
    assert {p.stem for p in SCRIPTS} == EXPECTED


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_script_runs(script, tmp_path):
    out = tmp_path / f"{script.stem}.png"
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, str(script), "--duration", "1.5", "--output", str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert out.is_file() and out.stat().st_size > 1000


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_script_has_docstring_and_flags(script):
    text = script.read_text()
    first = text.split('"""')[1]
    assert "\n" not in first.strip(), "the docstring must be one line"
    assert "def main(" in text and "parse(" in text
