"""docs/quickstart.md runs as written: every ```python block, in order, in one
namespace, in a fresh folder, on the example data shipped with jbr (no substitutions:
the page is written to be cheap enough to run in CI)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "quickstart.md"


def test_quickstart_runs_as_written(tmp_path, monkeypatch):
    matplotlib.use("Agg")
    blocks = re.findall(r"^```python[ \t]*\n(.*?)^```", PAGE.read_text(), flags=re.S | re.M)
    assert len(blocks) >= 5, "the quickstart lost its code"
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__quickstart__"}
    for k, code in enumerate(blocks):
        try:
            exec(compile(code, f"quickstart block {k + 1}", "exec"), ns)
        except Exception as exc:  # name the block that failed
            pytest.fail(f"docs/quickstart.md block {k + 1} failed: {exc!r}\n{code}")
    assert (tmp_path / "map_report" / "index.html").is_file()
    assert Path(ns["path"]).is_file()
    import matplotlib.pyplot as plt

    plt.close("all")
