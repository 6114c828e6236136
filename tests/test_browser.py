"""The headless-Chromium page check (tests/_browser.py) sees what it claims to: a
good page passes, and broken images, console errors, uncaught errors and a blank page
are each reported."""

import base64
import io

import matplotlib.pyplot as plt
import pytest

from _browser import check_page


def _png_b64() -> str:
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1, 2], [0, 1, 0], lw=4)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


@pytest.fixture(scope="module")
def pages(tmp_path_factory):
    d = tmp_path_factory.mktemp("pages")
    png = _png_b64()
    (d / "fig.png").write_bytes(base64.b64decode(png))
    (d / "good.html").write_text(
        "<!doctype html><html><head><title>ok</title></head><body><h1>A report</h1>"
        f"<img src='data:image/png;base64,{png}'><img src='fig.png'>"
        "<script>console.log('just a log');</script></body></html>")
    (d / "bad.html").write_text(
        "<!doctype html><html><head></head><body><h1>Broken</h1>"
        f"<img src='data:image/png;base64,{png}'><img src='missing.png'>"
        "<img src='data:image/png;base64,bm90IGEgcG5n'>"
        "<script>console.error('bad thing'); nosuchfunction();</script></body></html>")
    (d / "blank.html").write_text("<html><body style='background:#fff'></body></html>")
    return d


def test_good_page_passes(pages):
    page = check_page(pages / "good.html")
    page.assert_ok(min_images=2)
    assert page.images_total == 2 and page.screenshot.stat().st_size > 1000


def test_problems_are_reported(pages):
    page = check_page(pages / "bad.html")
    assert page.images_total == 3 and page.images_broken == 2, page
    assert any("missing.png" in b for b in page.broken)
    errs = "\n".join(page.console_errors)
    assert "console.error: bad thing" in errs
    assert "uncaught:" in errs and "nosuchfunction" in errs
    assert "failed to load <img>" in errs and "missing.png" in errs
    with pytest.raises(AssertionError, match="console errors"):
        page.assert_ok()


def test_blank_page_is_blank(pages):
    page = check_page(pages / "blank.html")
    assert page.console_errors == () and page.images_total == 0
    assert page.screenshot_std < 1e-3
    with pytest.raises(AssertionError, match="is blank"):
        page.assert_ok(min_images=0)
