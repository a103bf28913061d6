"""The recording as a user sees it: the Rerun web viewer in headless Chromium, the stored blueprint's
views on screen (read back from the screenshot with tesseract OCR)."""

import shutil
import subprocess

import pytest

from klperbench.report import viewer
from klperbench.train import Trainer

from conftest import TINY

WHY_NOT = viewer.available() or (None if shutil.which("tesseract") else "tesseract (Debian package tesseract-ocr) is not installed")


@pytest.mark.slow
@pytest.mark.skipif(WHY_NOT is not None, reason=f"no headless viewer here: {WHY_NOT}")
def test_web_viewer_shows_the_stored_blueprint(compose, tmp_path):
    result = Trainer(compose([*TINY, "buffer=klper"]), tmp_path / "run").run()
    png = viewer.screenshot([result.recording], tmp_path / "viewer.png", settle_s=40)
    assert png.stat().st_size > 20_000
    # OCR of the egui text is case-unsure on initials ("evaluation return"): compare lowercased
    text = subprocess.run(["tesseract", str(png), "stdout"], capture_output=True, text=True).stdout.lower()
    for title in ("evaluation return", "histogram of candidates", "quantiles of candidates"):
        assert title in text, (title, text)
    # the viewer server is gone once the screenshot is taken (no process left spinning a core)
    left = subprocess.run(["pgrep", "-f", f"rerun.*{result.recording}"], capture_output=True, text=True).stdout.split()
    assert left == []
