"""A screenshot of a recording as a user sees it: the Rerun web viewer, served on loopback, rendered
by headless Chromium (software WebGL), driven by Playwright.

    rerun --serve-web --bind 127.0.0.1 --port G --web-viewer-port W RUN.rrd
    chromium -> http://127.0.0.1:W?url=rerun+http://127.0.0.1:G/proxy&renderer=webgl

The native viewer needs a display and a GPU; the web viewer needs neither. Start-up takes tens of
seconds under software rendering.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def available() -> str | None:
    """None if a screenshot can be taken here, else why not."""
    if not Path(CHROMIUM).exists():
        return f"{CHROMIUM} is not installed (Debian package chromium)"
    try:
        import playwright  # noqa: F401
    except ImportError:
        return "the Python package playwright is not installed"
    if shutil.which("rerun", path=str(Path(sys.executable).parent)) is None and shutil.which("rerun") is None:
        return "the rerun command (rerun-sdk) is not on PATH"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout:.0f} s")


class StillFrames:
    """A `ready` test for `screenshot`: the viewer has loaded and laid out its views once `still`
    screenshots in a row are the same picture and it is not a blank page. The viewer repaints only
    while something changes (its loading spinner turns, data arrives, a view is laid out), so a frame
    that stays the same over `still` looks is one that is done; a blank page stays the same too, and
    does not count."""

    def __init__(self, still: int = 3, min_colours: int = 16):
        self.still, self.min_colours = still, min_colours
        self.last, self.same = None, 0

    def __call__(self, png: Path) -> bool:
        data = png.read_bytes()
        self.same = self.same + 1 if data == self.last else 1
        self.last = data
        return self.same >= self.still and _colours(png, self.min_colours) >= self.min_colours


def _colours(png: Path, enough: int) -> int:
    """How many colours the picture has, counted up to `enough`."""
    from PIL import Image

    with Image.open(png) as image:
        found = image.convert("RGB").getcolors(maxcolors=enough)
    return enough if found is None else len(found)  # None: more than `enough`


def screenshot(
    recordings: list[Path],
    png: Path,
    settle_s: float = 5.0,
    size=(1600, 1000),
    ready: Callable[[Path], bool] | None = None,
    timeout_s: float = 300.0,
    poll_s: float = 3.0,
) -> Path:
    """Serve `recordings` with the web viewer, wait `settle_s` seconds after the page loads, and save
    a PNG of the page; look again every `poll_s` seconds until `ready` (a test of the saved PNG; by
    default StillFrames(): the views are laid out) holds or `timeout_s` has passed since the page
    loaded: under software rendering a slow or busy CPU lays the views out late (in tens of seconds to
    minutes). The last PNG is kept either way."""
    ready = StillFrames() if ready is None else ready
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    grpc, web = _free_port(), _free_port()
    # Its own process group: the `rerun` entry point starts the viewer binary as a child, and
    # terminating only the entry point would leave the server running (and spinning a core).
    server = subprocess.Popen(
        [rerun, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc), "--web-viewer-port", str(web), *[str(r) for r in recordings]],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        _wait_for_port(web, 60)
        _wait_for_port(grpc, 60)
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        url = f"http://127.0.0.1:{web}?url={source}&renderer=webgl"
        png.parent.mkdir(parents=True, exist_ok=True)
        _capture(url, png, size, settle_s, ready, timeout_s, poll_s)
    finally:
        _stop_group(server)
    return png


def _capture(
    url: str, png: Path, size, settle_s: float, ready: Callable[[Path], bool] | None, timeout_s: float, poll_s: float = 10.0
) -> None:
    """Open `url` in headless Chromium and save screenshots to `png` until `ready(png)` holds (once,
    after settle_s, where ready is None) or timeout_s has passed since the page loaded. A screenshot
    waits for the page to draw a frame, which software WebGL on a busy CPU can hold back past
    Playwright's 30 s default: each one may take what is left of timeout_s, and one that times out
    counts as not ready."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport={"width": size[0], "height": size[1]})
        page.goto(url, wait_until="load", timeout=120_000)
        deadline = time.monotonic() + max(timeout_s, settle_s)
        page.wait_for_timeout(settle_s * 1000)
        saved = _shoot(page, png, deadline)
        while (ready is not None and not (saved and ready(png))) and time.monotonic() + poll_s <= deadline:
            page.wait_for_timeout(poll_s * 1000)
            saved = _shoot(page, png, deadline) or saved
        browser.close()
    if not saved:
        raise TimeoutError(f"the web viewer drew no frame to screenshot within {max(timeout_s, settle_s):.0f} s of loading")


def _shoot(page, png: Path, deadline: float) -> bool:
    """Save a screenshot of `page` to `png`, waiting for a frame until `deadline` (at least 30 s);
    False if none came, leaving an earlier PNG as it was."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.screenshot(path=str(png), timeout=max(deadline - time.monotonic(), 30.0) * 1000)
        return True
    except PlaywrightTimeout:
        return False


def _stop_group(process: subprocess.Popen) -> None:
    """SIGTERM to the server's whole process group, SIGKILL if it has not ended in 10 s."""
    try:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    except ProcessLookupError:
        pass
