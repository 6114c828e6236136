"""Open a local HTML page in headless Chromium and report what a reader would see.

    from _browser import check_page
    page = check_page(tmp_path / "rep" / "report.html")
    page.assert_ok()            # no console errors, every <img> loaded, not blank

How: the page is copied to a temporary folder with a ``<base href>`` pointing at its
own folder (relative links still resolve) and a small script injected first in
``<head>``; the script records ``console.error`` calls, uncaught errors, rejected
promises and resources that fail to load, and after the load event writes them, with
the status of every ``<img>`` (loaded means ``complete`` and ``naturalWidth > 0``), into
the DOM, which ``chromium --headless --dump-dom`` prints. A second run takes the
screenshot. Without Chromium the calling test is skipped, except under CI
(``JBR_CI=1``, set by ``.ci/run``), where it fails.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

__all__ = ["PageCheck", "check_page", "chromium"]

_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

_PROBE = r"""<script>(function () {
  var errs = [];
  var oldError = console.error;
  console.error = function () {
    errs.push("console.error: " + Array.prototype.map.call(arguments, String).join(" "));
    return oldError.apply(console, arguments);
  };
  window.addEventListener("error", function (e) {
    var t = e.target;
    if (t && t !== window && (t.src || t.href)) {
      errs.push("failed to load <" + t.tagName.toLowerCase() + "> " +
                String(t.src || t.href).slice(0, 200));
    } else {
      errs.push("uncaught: " + (e.message || String(e.error)) + " at " +
                (e.filename || "?") + ":" + (e.lineno || "?"));
    }
  }, true);
  window.addEventListener("unhandledrejection", function (e) {
    errs.push("unhandled rejection: " + String(e.reason));
  });
  window.addEventListener("load", function () {
    setTimeout(function () {
      var imgs = Array.prototype.map.call(document.images, function (im) {
        return {src: String(im.getAttribute("src") || "").slice(0, 120),
                ok: im.complete && im.naturalWidth > 0,
                width: im.naturalWidth, height: im.naturalHeight};
      });
      var out = JSON.stringify({errors: errs, images: imgs});
      var pre = document.createElement("pre");
      pre.id = "__jbr_page_check";
      pre.hidden = true;  // read from the DOM dump, never drawn
      pre.textContent = btoa(unescape(encodeURIComponent(out)));
      document.body.appendChild(pre);
    }, 0);
  });
})();</script>"""


@dataclass(frozen=True)
class PageCheck:
    """What headless Chromium saw on a page.

    Attributes
    ----------
    console_errors : tuple of str
        ``console.error`` calls, uncaught errors, rejected promises, failed resources.
    images_total, images_broken : int
        ``<img>`` elements, and those not loaded (``naturalWidth == 0``).
    broken : tuple of str
        The ``src`` (first 120 characters) of each broken image.
    screenshot : Path
        PNG of the page's first screen.
    screenshot_std : float
        Standard deviation of the screenshot's gray levels (0..1): ~0 for a blank page.
    """

    console_errors: tuple[str, ...]
    images_total: int
    images_broken: int
    broken: tuple[str, ...]
    screenshot: Path
    screenshot_std: float

    def assert_ok(self, *, min_images: int = 1, min_std: float = 0.02) -> None:
        """No console errors, at least ``min_images`` images and all loaded, and a
        screenshot that is not blank."""
        assert not self.console_errors, f"console errors: {self.console_errors}"
        assert self.images_total >= min_images, (
            f"{self.images_total} <img> on the page, expected at least {min_images}")
        assert self.images_broken == 0, (
            f"{self.images_broken} of {self.images_total} images not loaded: {self.broken}")
        assert self.screenshot_std > min_std, (
            f"screenshot {self.screenshot} is blank (gray-level std "
            f"{self.screenshot_std:.4f} <= {min_std})")


def chromium() -> str:
    """Path of the Chromium binary; skip the test without one (fail under JBR_CI=1)."""
    for name in _NAMES:
        path = shutil.which(name)
        if path:
            return path
    msg = ("headless Chromium not found (looked for " + ", ".join(_NAMES) + "); install "
           "Debian's chromium package: apt-get install -y chromium")
    if os.environ.get("JBR_CI"):
        pytest.fail(msg + " - required under CI (JBR_CI is set)")
    pytest.skip(msg)


def _run(exe: str, args: list[str], url: str, timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="jbr-chromium-") as profile:
        cmd = [exe, "--headless", "--disable-gpu", "--no-sandbox", "--disable-dev-shm-usage",
               "--no-first-run", "--no-default-browser-check", "--disable-extensions",
               "--hide-scrollbars", f"--user-data-dir={profile}", *args, url]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              check=False)


def _gray_std(png: Path) -> float:
    import matplotlib.image as mpimg

    img = np.asarray(mpimg.imread(png), dtype=float)
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    return float(img.std())


def check_page(path: str | os.PathLike, *, width: int = 1200, height: int = 1600,
               budget_ms: int = 10000, timeout: float = 120.0,
               screenshot: str | os.PathLike | None = None) -> PageCheck:
    """Load the local HTML file ``path`` in headless Chromium and check what it shows.

    Parameters
    ----------
    path : path
        The HTML file (not modified; a copy with the probe script is loaded).
    width, height : int
        Window size, px (the screenshot's size).
    budget_ms : int
        Virtual time Chromium gives the page to load and run, ms.
    timeout : float
        Wall-clock limit of each Chromium run, s.
    screenshot : path, optional
        Where to write the PNG (default: next to the probe copy, in a temporary folder
        that is kept for inspection).
    """
    exe = chromium()
    src = Path(path).resolve()
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no such HTML file")
    text = src.read_text(encoding="utf-8")
    inject = f'<base href="{src.parent.as_uri()}/">' + _PROBE
    m = re.search(r"<head[^>]*>", text, flags=re.I)
    if m is None:
        m = re.search(r"<html[^>]*>", text, flags=re.I)
    probed = (text[: m.end()] + inject + text[m.end():]) if m else inject + text
    work = Path(tempfile.mkdtemp(prefix="jbr-page-"))
    page = work / src.name
    page.write_text(probed, encoding="utf-8")
    url = page.as_uri()

    dom = _run(exe, [f"--virtual-time-budget={budget_ms}", "--dump-dom"], url, timeout)
    found = re.search(r'<pre id="__jbr_page_check"[^>]*>([A-Za-z0-9+/=]*)</pre>', dom.stdout)
    if found is None:
        raise RuntimeError(f"chromium did not run the page probe on {src} (exit "
                           f"{dom.returncode}); stderr:\n{dom.stderr[-3000:]}")
    res = json.loads(base64.b64decode(found.group(1)).decode("utf-8"))

    shot = Path(screenshot) if screenshot is not None else work / "screenshot.png"
    run = _run(exe, [f"--virtual-time-budget={budget_ms}", f"--window-size={width},{height}",
                     f"--screenshot={shot}"], url, timeout)
    if not shot.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {src} (exit "
                           f"{run.returncode}); stderr:\n{run.stderr[-3000:]}")
    imgs = res["images"]
    bad = tuple(i["src"] for i in imgs if not i["ok"])
    return PageCheck(console_errors=tuple(res["errors"]), images_total=len(imgs),
                     images_broken=len(bad), broken=bad, screenshot=shot,
                     screenshot_std=_gray_std(shot))
