"""Screenshots of recorded Meshcat pages (:func:`visadapt.viz.viewer.record_html`) with headless
Chromium: the browser found on the machine, the flags that keep it off the network, and a
script that freezes the animation at a given time before the shot."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from ..errors import VisadaptError

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)


class BrowserNotFound(VisadaptError, FileNotFoundError):
    """No Chromium/Chrome executable to take screenshots with."""

    def __init__(self, tried):
        self.tried = tuple(tried)
        super().__init__(
            "no headless browser found (tried " + ", ".join(self.tried) + "); install "
            "Chromium (Debian: apt-get install chromium) or set VISADAPT_BROWSER"
        )


class ScreenshotFailed(VisadaptError, RuntimeError):
    """The browser ran but produced no image."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"screenshot failed: {reason}")


def find_browser() -> str:
    """Path of a Chromium-like browser (``$VISADAPT_BROWSER`` first)."""
    names = [os.environ["VISADAPT_BROWSER"]] if os.environ.get("VISADAPT_BROWSER") else []
    names += BROWSERS
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    raise BrowserNotFound(names)


_FREEZE_JS = """<script>
(function freeze() {  // visadapt: stop the animation at a given time before the shot
  if (typeof viewer === "undefined" || !viewer.animator.actions.length) {
    setTimeout(freeze, 20); return; }
  viewer.animator.play(); viewer.animator.pause(); viewer.animator.seek(%s);
})();
</script>"""


def screenshot_html(html_path, png_path, size=(960, 720), *, time: float | None = None,
                    budget_ms: int = 4000, timeout: float = 45, attempts: int = 3,
                    hide_controls: bool = True) -> Path:
    """Render a (meshcat) HTML file to PNG with headless Chromium.

    Args:
        html_path: the page, e.g. from :func:`record_html`.
        png_path: the PNG to write.
        size: window ``(width, height)`` [px].
        time: animation time [s] shown (the animation is paused there; None: its end).
        budget_ms: virtual time given to the page to load and render [ms]. Too small a budget
            (about 1 s here) makes Chromium hang instead of taking the shot.
        timeout: wall-clock limit of one attempt [s]; attempts: tries before giving up.
        hide_controls: hide meshcat's control panel in the shot.

    Raises:
        BrowserNotFound: no Chromium/Chrome on the PATH (or ``$VISADAPT_BROWSER``).
        ScreenshotFailed: no image after ``attempts`` tries.
    """
    browser = find_browser()
    html_path, png_path = Path(html_path).resolve(), Path(png_path).resolve()
    if not html_path.is_file():
        raise ScreenshotFailed(f"no such file: {html_path}")
    png_path.parent.mkdir(parents=True, exist_ok=True)
    extra = _FREEZE_JS % ("1e9" if time is None else float(time))
    if hide_controls:
        extra += "<style>.dg {display: none !important;}</style>"
    reason = "not run"
    with tempfile.TemporaryDirectory(prefix="visadapt-chromium-") as tmp:
        page = Path(tmp, "page.html")  # a copy, with the additions at the end of <body>
        html = html_path.read_text(encoding="utf-8")
        cut = html.rfind("</body>")
        page.write_text(html[:cut] + extra + html[cut:] if cut >= 0 else html + extra,
                        encoding="utf-8")
        for attempt in range(attempts):
            png_path.unlink(missing_ok=True)
            reason = _run_browser(
                [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp}/profile{attempt}",
                 f"--window-size={int(size[0])},{int(size[1])}",
                 f"--virtual-time-budget={int(budget_ms)}", f"--screenshot={png_path}",
                 page.as_uri()], timeout)
            if png_path.is_file() and png_path.stat().st_size > 0:
                return png_path
    raise ScreenshotFailed(f"{browser} wrote no image in {attempts} attempt(s): {reason}")


def _run_browser(cmd, timeout) -> str:
    """Run the browser in its own process group; kill that group if it hangs."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the hung browser and its helpers
        proc.communicate()
        return f"timed out after {timeout:g} s"
    lines = err.decode(errors="replace").strip().splitlines()
    return f"exit code {proc.returncode}: " + " | ".join(lines[-2:])
