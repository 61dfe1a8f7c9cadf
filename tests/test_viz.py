"""HTML export in real headless Chromium, figures read back from matplotlib, the view command."""

from __future__ import annotations

import base64
import fcntl
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from importlib import resources
from pathlib import Path
from typing import IO

import numpy as np
import pytest
from PIL import Image

import jointshield as js
from jointshield import viz

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def _browser() -> str | None:
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    return None


#: Seconds after which a render that has not finished is stopped (a hang guard; the slowest
#: renders seen on a loaded 2-core machine took about a minute).
RENDER_HANG_GUARD = 900.0

#: Resolves once the player has set ``document.body.dataset.ready`` ("1", or "error"), two
#: animation frames later, so that the scene it loaded has been drawn.
_READY = """new Promise((resolve) => {
  const ready = () => document.body && document.body.dataset.ready;
  const done = () => {
    if (!ready()) return false;
    requestAnimationFrame(() => requestAnimationFrame(() => resolve(ready())));
    return true;
  };
  if (!done()) {
    new MutationObserver((_, observer) => done() && observer.disconnect())
      .observe(document.documentElement, { attributes: true, childList: true, subtree: true });
  }
})"""


class _DevTools:
    """Chromium's DevTools protocol over ``--remote-debugging-pipe`` (NUL-terminated JSON on fds 3, 4)."""

    def __init__(self, log: IO[bytes], send: int, receive: int) -> None:
        self.log, self.ids, self.buffer, self.events = log, 0, b"", []
        self.out, self.inp = os.fdopen(send, "wb", buffering=0), os.fdopen(receive, "rb")

    def close(self) -> None:
        self.out.close()
        self.inp.close()

    def _message(self) -> dict:
        while b"\0" not in self.buffer:
            chunk = self.inp.read1(1 << 16)
            if not chunk:
                self.log.seek(0)
                err = self.log.read().decode(errors="replace")
                raise AssertionError(f"Chromium closed its DevTools pipe: {err[-2000:]}")
            self.buffer += chunk
        raw, self.buffer = self.buffer.split(b"\0", 1)
        msg = json.loads(raw)
        if msg.get("method") == "Runtime.exceptionThrown":  # the page cannot be trusted to get ready
            raise AssertionError(f"the page threw: {msg['params']['exceptionDetails']}")
        return msg

    def event(self, method: str) -> dict:
        """The parameters of the next event ``method``, including those that arrived during a call."""
        while True:
            msg = self.events.pop(0) if self.events else self._message()
            if msg.get("method") == method:
                return msg["params"]

    def call(self, method: str, session: str | None = None, **params: object) -> dict:
        self.ids += 1
        cmd: dict[str, object] = {"id": self.ids, "method": method, "params": params}
        if session is not None:
            cmd["sessionId"] = session
        self.out.write(json.dumps(cmd).encode() + b"\0")
        while True:
            msg = self._message()
            if msg.get("id") == self.ids:
                assert "error" not in msg, f"{method}: {msg['error']}"
                return msg["result"]
            if "method" in msg:
                self.events.append(msg)


def _high_fd(fd: int) -> int:
    """``fd`` moved to a number >= 10, so that the shell's ``3<&…`` and ``4>&…`` cannot clobber it."""
    out = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return out


def _screenshot(html: Path, fragment: str, out: Path) -> np.ndarray:
    """Render ``html#fragment`` in headless Chromium with the network disabled; return RGB pixels.

    The screenshot is taken once the page reports its scene loaded (``document.body.dataset.ready``)
    and drawn, not after a time budget."""
    exe = _browser()
    if exe is None:
        pytest.skip(f"no Chromium executable found (looked for {', '.join(BROWSERS)}); install chromium")
    assert 'dataset.ready = "1"' in html.read_text(), f"{html.name} sets no ready marker to wait for"
    with (
        tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile,  # a killed Chromium leaves files
        tempfile.TemporaryFile() as log,
    ):
        cmd = [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--proxy-server=127.0.0.1:9",
            "--proxy-bypass-list=<-loopback>",
            f"--user-data-dir={profile}",
            "--window-size=800,600",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        to_r, to_w = map(_high_fd, os.pipe())
        from_r, from_w = map(_high_fd, os.pipe())
        shell = ["bash", "-c", f'exec "$@" 3<&{to_r} 4>&{from_w} {to_r}<&- {from_w}>&-', "bash", *cmd]
        proc = subprocess.Popen(
            shell, stdout=subprocess.DEVNULL, stderr=log, pass_fds=(to_r, from_w), start_new_session=True
        )
        os.close(to_r)
        os.close(from_w)
        devtools = _DevTools(log, to_w, from_r)
        # a hang guard, not a performance check: a page that never gets ready would otherwise block
        # the suite; killing Chromium closes its pipe and the wait fails with the browser's log
        guard = threading.Timer(RENDER_HANG_GUARD, os.killpg, (proc.pid, signal.SIGKILL))
        guard.start()
        try:
            target = devtools.call("Target.createTarget", url="about:blank")["targetId"]
            session = devtools.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            devtools.call("Page.enable", session)
            devtools.call("Runtime.enable", session)
            devtools.call(
                "Emulation.setDeviceMetricsOverride", session, width=800, height=600, deviceScaleFactor=1, mobile=False
            )
            url = html.resolve().as_uri()
            devtools.call("Page.navigate", session, url=url + "#" + fragment)
            while not devtools.event("Page.frameNavigated")["frame"]["url"].startswith(url):
                pass  # the blank page the target opened with
            devtools.event("Page.loadEventFired")
            ready = devtools.call("Runtime.evaluate", session, expression=_READY, awaitPromise=True, returnByValue=True)
            state = ready["result"].get("value")
            assert state == "1", f"{html.name}#{fragment}: the page reports ready={state!r}"
            png = devtools.call("Page.captureScreenshot", session, format="png")["data"]
            out.write_bytes(base64.b64decode(png))
        finally:
            guard.cancel()
            devtools.close()
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert out.is_file(), f"Chromium wrote no screenshot for {html.name}#{fragment}"
    return np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)


def _changed(a: np.ndarray, b: np.ndarray, tol: int = 40) -> float:
    """Share of pixels whose colour differs by more than ``tol`` in some channel."""
    assert a.shape == b.shape
    return float(np.mean(np.abs(a - b).max(axis=2) > tol))


def _red(img: np.ndarray) -> float:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return float(np.mean((r > 150) & (g < 70) & (b < 70)))


# ---------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def panda() -> js.Robot:
    return js.Robot.from_example("panda")


@pytest.fixture(scope="module")
def panda_runs(panda: js.Robot) -> tuple[js.Shield, dict[str, js.Trajectory]]:
    shield = js.Shield(panda)
    q0 = panda.neutral()
    target = q0.copy()
    target[panda.q_index[panda.limited]] = panda.upper[panda.limited] + 0.3
    pd = js.JointPD(panda, target)
    runs = {
        "shielded": js.simulate(panda, shield.wrap(pd), q0, None, 1.2, 1e-3, label="shielded"),
        "unshielded": js.simulate(panda, pd, q0, None, 1.2, 1e-3, label="unshielded"),
    }
    return shield, runs


@pytest.fixture(scope="module")
def planar() -> js.Robot:
    return js.Robot.from_profile("planar3")


@pytest.fixture(scope="module")
def planar_run(planar: js.Robot) -> js.Trajectory:
    q0 = planar.neutral()
    return js.simulate(planar, js.JointPD(planar, planar.upper + 0.3, kp=50.0, kd=5.0), q0, None, 1.5, 1e-3)


# ---------------------------------------------------------------------------------------------- HTML
@pytest.mark.slow
def test_panda_html_in_chromium(tmp_path: Path, panda: js.Robot, panda_runs) -> None:
    shield, runs = panda_runs
    html = tmp_path / "panda.html"
    res = viz.export_html(panda, runs, html, shield=shield)
    assert res.path == html and res.size_bytes == html.stat().st_size > 100_000
    assert res.frames == 37 and res.duration == pytest.approx(1.2)

    t_late = 1.0
    k = int(np.searchsorted(runs["unshielded"].t, t_late))
    assert runs["unshielded"].margin[k].min() < 0.0  # the unshielded arm is past a limit then

    empty = _screenshot(html, "t=0.1&hide=1&overlay=0", tmp_path / "empty.png")
    early = _screenshot(html, "t=0.1&overlay=0&colors=0", tmp_path / "early.png")
    late = _screenshot(html, f"t={t_late}&overlay=0&colors=0", tmp_path / "late.png")
    coloured = _screenshot(html, f"t={t_late}&overlay=0", tmp_path / "coloured.png")

    # the viewer rendered a scene (sky gradient and grid), not a blank page
    assert empty.std() > 10.0
    # the robots are in view: a meaningful share of pixels differs from the empty scene
    assert _changed(early, empty) > 0.008
    # the animation moves: two times differ with the colour coding and overlays off
    assert _changed(early, late) > 0.005
    # colour coding: links of joints past their limit are red
    assert _red(coloured) > 0.003 > _red(late)


@pytest.mark.slow
def test_planar3_html_primitive_geometry(tmp_path: Path, planar: js.Robot, planar_run: js.Trajectory) -> None:
    html = tmp_path / "planar3.html"
    res = viz.export_html(planar, planar_run, html, fps=20)
    assert res.frames == 31
    empty = _screenshot(html, "t=0&hide=1&overlay=0", tmp_path / "empty.png")
    start = _screenshot(html, "t=0&overlay=0&colors=0", tmp_path / "start.png")
    later = _screenshot(html, "t=1.2&overlay=0&colors=0", tmp_path / "later.png")
    assert _changed(start, empty) > 0.005
    assert _changed(start, later) > 0.005


def test_html_is_self_contained(tmp_path: Path, planar: js.Robot, planar_run: js.Trajectory) -> None:
    html = tmp_path / "p.html"
    viz.export_html(planar, {"a": planar_run, "b": planar_run}, html, compress=False)
    text = html.read_text()
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=|<img[^>]+src=", text)
    data = json.loads(re.search(r'id="jointshield-data">(.*?)</script>', text, re.S).group(1))
    assert [r["label"] for r in data["robots"]] == ["a", "b"]
    assert data["fps"] == 30.0 and data["duration"] == pytest.approx(1.5)
    # the two arms stand apart and the second clones the first one's visuals
    assert not np.allclose(data["robots"][0]["anchor"], data["robots"][1]["anchor"])
    assert len(data["clones"]) == 3
    # a joint driven past its limit is marked red ("2") from some frame on
    states = [g["states"] for g in data["robots"][0]["geoms"]]
    assert any("2" in s for s in states)


def test_export_errors_and_no_mutation(tmp_path: Path, planar: js.Robot, planar_run: js.Trajectory) -> None:
    q_before = planar_run.q.copy()
    meta_before = dict(planar_run.meta)
    with pytest.raises(js.ConfigurationError, match="fps"):
        viz.export_html(planar, planar_run, tmp_path / "x.html", fps=0)
    with pytest.raises(js.InvalidInputError, match="label"):
        viz.export_html(planar, {"a/b": planar_run}, tmp_path / "x.html")
    with pytest.raises(js.InvalidInputError, match="empty"):
        viz.export_html(planar, {}, tmp_path / "x.html")
    bad = js.Trajectory(
        **{k: getattr(planar_run, k) for k in ("t", "v", "tau_nominal", "tau", "tau_applied", "margin")},
        q=planar_run.q[:, :2],
    )
    with pytest.raises(js.InvalidInputError, match="shape"):
        viz.export_html(planar, bad, tmp_path / "x.html")
    viz.export_html(planar, planar_run, tmp_path / "ok.html")
    np.testing.assert_array_equal(planar_run.q, q_before)
    assert planar_run.meta == meta_before
    assert not hasattr(planar.model, "jointshield")


PLAYER_FILES = ("player.html", "player.css", "player.js")


def test_player_files_are_package_data(tmp_path: Path, planar: js.Robot, planar_run: js.Trajectory) -> None:
    files = {name: resources.files("jointshield.viz").joinpath(name) for name in PLAYER_FILES}
    for name, f in files.items():
        assert f.is_file(), f"{name} is not shipped in the jointshield.viz package"
    html = tmp_path / "p.html"
    viz.export_html(planar, planar_run, html, compress=False, title="planar & <co>")
    text = html.read_text(encoding="utf-8")
    script, style = (files[n].read_text(encoding="utf-8") for n in ("player.js", "player.css"))
    assert "document.body.dataset.ready" in script and ".js-label" in style
    # the page is player.html with its fields filled: the player's style and script verbatim, no field left
    assert f"<style>\n{style}</style>" in text
    assert f"<script>\n\n{script}\n</script>\n</body>" in text
    assert "<title>planar &amp; &lt;co></title>" in text
    template = files["player.html"].read_text(encoding="utf-8")
    fields = re.findall(r"\{(\w+)\}", template)
    assert sorted(fields) == ["animation", "data", "player", "scene", "style", "title", "viewer_js"]
    assert not re.search(r"\{(" + "|".join(fields) + r")\}", text)
    head = template[: template.index("{title}")]
    assert text.startswith(head)


def test_public_names_and_lazy_matplotlib() -> None:
    assert viz.__all__ == sorted(viz.__all__)
    assert {"ExportResult", "export_html", "plot", "view_main", "BAND_COLOR", "LIMIT_COLOR"} <= set(viz.__all__)
    for name in viz.__all__:
        assert getattr(viz, name) is not None
    root = Path(js.__file__).resolve().parents[1]
    code = "import sys, jointshield.viz; print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))"
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root, check=True)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------------------------------- figures
def _patch_y(patch) -> tuple[float, float]:
    ys = patch.get_path().transformed(patch.get_patch_transform()).vertices[:, 1]
    return float(ys.min()), float(ys.max())


def test_plot_png_limits_bands_energy(tmp_path: Path, panda: js.Robot, panda_runs) -> None:
    shield, runs = panda_runs
    png = tmp_path / "fig.png"
    fig = viz.plot(runs, panda, png, shield=shield)
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[0] > 500 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # written and not blank
    band = shield.parameters.band
    assert len(fig.axes) == 2 * panda.nv + 1
    for i in range(panda.nv):
        ax = fig.axes[2 * i]
        lower = [ln for ln in ax.get_lines() if ln.get_gid() == "lower_limit"]
        upper = [ln for ln in ax.get_lines() if ln.get_gid() == "upper_limit"]
        assert len(lower) == len(upper) == 1
        np.testing.assert_allclose(lower[0].get_ydata(), panda.lower[i])
        np.testing.assert_allclose(upper[0].get_ydata(), panda.upper[i])
        spans = sorted(_patch_y(p) for p in ax.patches if p.get_gid() == "band")
        np.testing.assert_allclose(
            spans, [(panda.lower[i], panda.lower[i] + band[i]), (panda.upper[i] - band[i], panda.upper[i])]
        )
        # the position curve is the trajectory's
        curve = ax.get_lines()[0]
        np.testing.assert_allclose(curve.get_ydata(), runs["shielded"].q[:, panda.q_index[i]])
    energy = [ln for ln in fig.axes[-1].get_lines() if ln.get_gid() == "energy"]
    assert len(energy) == 2
    tr = runs["shielded"]
    assert energy[0].get_ydata()[0] == pytest.approx(shield.energy(tr.q[0], tr.v[0]))


def test_plot_formats(tmp_path: Path, planar: js.Robot, planar_run: js.Trajectory) -> None:
    fig = viz.plot(planar_run, planar, tmp_path / "fig.svg")
    assert (tmp_path / "fig.svg").read_text().lstrip().startswith(("<?xml", "<svg"))
    assert len(fig.axes) == 2 * planar.nv  # no shield: no energy panel
    assert not [p for ax in fig.axes for p in ax.patches if p.get_gid() == "band"]
    viz.plot(planar_run, planar, tmp_path / "fig.pdf")
    assert (tmp_path / "fig.pdf").read_bytes().startswith(b"%PDF")
    with pytest.raises(js.ConfigurationError, match=r"\.png, \.svg, \.pdf"):
        viz.plot(planar_run, planar, tmp_path / "fig.jpg")


# ---------------------------------------------------------------------------------------------- CLI
def test_view_main(tmp_path: Path, planar_run: js.Trajectory, capsys) -> None:
    run = planar_run.save(tmp_path / "run.npz")
    html, png = tmp_path / "out.html", tmp_path / "out.png"
    assert viz.view_main([str(run), "--html", str(html), "--plot", str(png)]) == 0
    assert html.stat().st_size > 10_000 and png.stat().st_size > 10_000
    assert "wrote" in capsys.readouterr().out
    assert viz.view_main([str(run), "--robot", "no_such_robot", "--plot", str(png)]) == 2
    assert "no_such_robot" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        viz.view_main([str(run)])


def test_python_m_jointshield_viz(tmp_path: Path, planar_run: js.Trajectory) -> None:
    run = planar_run.save(tmp_path / "run.npz")
    root = Path(js.__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "jointshield.viz", str(run), "--robot", "planar3", "--plot", str(tmp_path / "f.png")]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, check=False)
    assert out.returncode == 0, out.stderr
    assert f"wrote {tmp_path / 'f.png'}" in out.stdout and (tmp_path / "f.png").stat().st_size > 1000
    out = subprocess.run([sys.executable, "-m", "jointshield.viz", "--help"], capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.startswith("usage: jointshield view") and "--html" in out.stdout


def test_view_main_panda_by_meta_name(tmp_path: Path, panda_runs) -> None:
    _, runs = panda_runs
    files = [str(tr.save(tmp_path / f"{label}.npz")) for label, tr in runs.items()]
    png = tmp_path / "panda.png"
    assert viz.view_main([*files, "--plot", str(png)]) == 0  # robot from meta["robot"] == "panda"
    assert png.stat().st_size > 10_000
