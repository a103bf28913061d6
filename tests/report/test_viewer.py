"""The recording as a user sees it: the Rerun web viewer in headless Chromium, the stored blueprint's
views on screen (read back from the screenshot with tesseract OCR)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY, klperbench_cli

from klperbench.report import viewer

WHY_NOT = viewer.available() or (None if shutil.which("tesseract") else "tesseract (Debian package tesseract-ocr) is not installed")


TITLES = ("evaluation return", "histogram of candidates", "quantiles of candidates")


def _ocr(png) -> str:
    """The screenshot's text, lowercased: OCR of the egui text is case-unsure on initials ("Evaluation return")."""
    return subprocess.run(["tesseract", str(png), "stdout"], capture_output=True, text=True).stdout.lower()


class _FakePlaywright:
    """Just enough of playwright.sync_api for viewer._capture: a page whose first `stalls` screenshots
    time out (no frame drawn) and whose later ones write the shot's number to the PNG."""

    class TimeoutError(Exception):
        pass

    def __init__(self, stalls: int):
        self.stalls, self.shots, self.timeouts_ms = stalls, 0, []

    def sync_playwright(self):
        fake = self

        class Page:
            def goto(self, url, **kw):
                pass

            def wait_for_timeout(self, ms):
                pass

            def screenshot(self, path, timeout):
                fake.timeouts_ms.append(timeout)
                fake.shots += 1
                if fake.shots <= fake.stalls:
                    raise fake.TimeoutError("Page.screenshot: Timeout exceeded")
                Path(path).write_text(str(fake.shots))

        class Browser:
            def new_page(self, **kw):
                return Page()

            def close(self):
                pass

        class Context:
            chromium = type("Chromium", (), {"launch": lambda self, **kw: Browser()})()

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                return False

        return Context()


def _fake_playwright(monkeypatch, stalls: int) -> _FakePlaywright:
    import sys
    import types

    fake = _FakePlaywright(stalls)
    module = types.ModuleType("playwright.sync_api")
    module.sync_playwright, module.TimeoutError = fake.sync_playwright, _FakePlaywright.TimeoutError
    monkeypatch.setitem(sys.modules, "playwright.sync_api", module)
    return fake


def test_a_screenshot_that_times_out_counts_as_not_ready_and_is_taken_again(monkeypatch, tmp_path):
    fake = _fake_playwright(monkeypatch, stalls=2)
    png = tmp_path / "viewer.png"
    viewer._capture("http://x", png, (800, 600), settle_s=0, ready=lambda p: p.read_text() == "4", timeout_s=60, poll_s=0)
    assert fake.shots == 4 and png.read_text() == "4"
    # each shot may wait for a frame for what is left of the time, never less than Playwright's 30 s
    assert all(30_000 <= t <= 60_000 for t in fake.timeouts_ms), fake.timeouts_ms


def test_a_viewer_that_never_draws_a_frame_is_an_error_naming_the_wait(monkeypatch, tmp_path):
    _fake_playwright(monkeypatch, stalls=10**6)
    with pytest.raises(TimeoutError, match=r"drew no frame to screenshot within 5 s"):
        viewer._capture("http://x", tmp_path / "viewer.png", (800, 600), settle_s=0, ready=None, timeout_s=5, poll_s=10)
    assert not (tmp_path / "viewer.png").exists()


@pytest.mark.minutes
@pytest.mark.skipif(WHY_NOT is not None, reason=f"no headless viewer here: {WHY_NOT}")
def test_the_report_takes_a_viewer_screenshot_of_the_stored_blueprint_by_default(tmp_path):
    """`klperbench-report RUN` as typed (no --no-screenshot) on a KLPER run: the report holds viewer.png,
    the Rerun web viewer in headless Chromium once its views are laid out (viewer.StillFrames), and the
    stored blueprint's views are on it (their titles read back with tesseract OCR); index.md and
    index.html show it under the run it shows, and no viewer server is left running."""
    run = tmp_path / "run"
    r = klperbench_cli([*TINY, "buffer=klper", f"hydra.run.dir={run}"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    exe = Path(sys.executable).with_name("klperbench-report")
    r = subprocess.run([str(exe), str(run), "-o", str(tmp_path / "report")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    png = tmp_path / "report" / "viewer.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    text = _ocr(png)
    for title in TITLES:
        assert title in text, (title, text)
    md = (tmp_path / "report" / "index.md").read_text()
    assert f"### The Rerun viewer on {run.name}" in md and "![viewer](viewer.png)" in md
    assert '<img src="viewer.png"' in (tmp_path / "report" / "index.html").read_text()
    # the viewer server is gone once the screenshot is taken (no process left spinning a core)
    left = subprocess.run(["pgrep", "-f", f"rerun.*{run / 'recording.rrd'}"], capture_output=True, text=True).stdout.split()
    assert left == []


def _picture(path: Path, colours: int, seed: int = 0) -> Path:
    """A 64 x 64 PNG with `colours` distinct colours (1: blank), the same bytes for the same arguments."""
    from PIL import Image

    image = Image.new("RGB", (64, 64))
    image.putdata([((i * 37 + seed) % colours * 4 % 256, (i % colours) * 3 % 256, seed % 256) for i in range(64 * 64)])
    image.save(path)
    return path


def test_still_frames_is_ready_after_three_same_pictures_and_never_on_a_blank_page(tmp_path):
    still = viewer.StillFrames()
    a, b = _picture(tmp_path / "a.png", 40), _picture(tmp_path / "b.png", 40, seed=1)
    shot = tmp_path / "shot.png"
    seen = []
    for source in (a, a, b, b, b, b):  # changes on the third look, then stays
        shot.write_bytes(source.read_bytes())
        seen.append(still(shot))
    assert seen == [False, False, False, False, True, True]
    blank, shot_blank = viewer.StillFrames(), tmp_path / "blank.png"
    _picture(shot_blank, 1)
    assert [blank(shot_blank) for _ in range(5)] == [False] * 5  # the same blank page stays not ready
    few = viewer.StillFrames()
    _picture(shot, 15)
    assert [few(shot) for _ in range(3)] == [False] * 3  # 15 colours: under the 16 a drawn view has
