"""The recording as a user sees it: the Rerun web viewer in headless Chromium, the stored blueprint's
views on screen (read back from the screenshot with tesseract OCR)."""

import shutil
import subprocess

import pytest

from klperbench.report import viewer
from klperbench.train import Trainer

from conftest import TINY

WHY_NOT = viewer.available() or (None if shutil.which("tesseract") else "tesseract (Debian package tesseract-ocr) is not installed")


TITLES = ("evaluation return", "histogram of candidates", "quantiles of candidates")


def _ocr(png) -> str:
    """The screenshot's text, lowercased: OCR of the egui text is case-unsure on initials ("Evaluation return")."""
    return subprocess.run(["tesseract", str(png), "stdout"], capture_output=True, text=True).stdout.lower()


@pytest.mark.slow
@pytest.mark.skipif(WHY_NOT is not None, reason=f"no headless viewer here: {WHY_NOT}")
def test_web_viewer_shows_the_stored_blueprint(compose, tmp_path):
    result = Trainer(compose([*TINY, "buffer=klper"]), tmp_path / "run").run()
    # A slow or busy CPU (software WebGL beside the other test worker) lays the views out late, and
    # OCR of a frame caught mid-layout misreads titles: look again until all three read, up to 3 minutes.
    png = viewer.screenshot([result.recording], tmp_path / "viewer.png", settle_s=20, timeout_s=180,
                            ready=lambda png: all(title in _ocr(png) for title in TITLES))
    assert png.stat().st_size > 20_000
    text = _ocr(png)
    for title in TITLES:
        assert title in text, (title, text)
    # the viewer server is gone once the screenshot is taken (no process left spinning a core)
    left = subprocess.run(["pgrep", "-f", f"rerun.*{result.recording}"], capture_output=True, text=True).stdout.split()
    assert left == []
