"""The code in the README and the docs runs as written, on the robots it names."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import jointshield as js

ROOT = Path(__file__).resolve().parent.parent


def _blocks(path: Path, after: str) -> list[str]:
    """The ```python blocks of ``path`` below the heading ``after``, up to the next heading."""
    text = path.read_text()
    start = text.index(after)
    end = text.find("\n## ", start + len(after))
    return re.findall(r"```python\n(.*?)```", text[start : end if end > 0 else None], re.S)


@pytest.mark.parametrize("urdf", ["kinova_description/robots/kinova.urdf", "panda_description/urdf/panda.urdf"])
def test_readme_quick_start_runs(urdf: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    code = _blocks(ROOT / "README.md", "## Wrap your controller")[0]  # the quick start; the rest are fragments
    path = js.example_robot_data_dir() / urdf  # kinova has continuous joints: nq = 9, nv = 6
    code = code.replace('"my_arm.urdf"', repr(str(path))).replace("duration=3.0", "duration=0.2")
    monkeypatch.chdir(tmp_path)
    scope: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
    traj = scope["traj"]
    assert isinstance(traj, js.Trajectory) and not traj.violated
    assert js.Trajectory.load(tmp_path / "run.npz").meta["robot_source"]["urdf"] == str(path)


def test_readme_rate_limited_snippet_runs(capsys: pytest.CaptureFixture[str]) -> None:
    (code,) = _blocks(ROOT / "README.md", "## Rate-limited torque interfaces")
    scope: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
    step = float(capsys.readouterr().out.split()[-1])
    assert 0.0 < step <= 1.0 + 1e-12  # a 50 N·m nominal, clamped to 1 N·m in one period
    assert scope["shield"].torque_rate.tolist() == [1000.0] * 7  # type: ignore[attr-defined]


def test_visualization_doc_snippets_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    doc = ROOT / "docs" / "visualization.md"
    blocks = re.findall(r"```python\n(.*?)```", doc.read_text(), re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        exec(compile(code.replace("duration=2.0", "duration=0.2"), str(doc.name), "exec"), {})  # noqa: S102


def test_api_reference_is_current() -> None:
    from jointshield.apidoc import api_markdown

    committed = (ROOT / "docs" / "api.md").read_text()
    assert committed == api_markdown(), "docs/api.md is stale: run python -m jointshield.apidoc docs/api.md"
    for name in js.__all__:
        assert f"### `jointshield.{name}`" in committed
