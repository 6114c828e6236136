"""Write one benchmark's section into bench/RESULTS.md, leaving the others in place.

Each benchmark owns the block between ``<!-- BEGIN name -->`` and ``<!-- END name -->``;
running it again replaces only that block. The machine is named in every block.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
from pathlib import Path

RESULTS = Path(__file__).with_name("RESULTS.md")


def _revision() -> str:
    """The checked-out commit (and whether tracked files other than this file's output,
    RESULTS.md, which earlier benchmarks of the same run may have written, differ)."""
    here = Path(__file__).parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], capture_output=True,
                             text=True, check=False, cwd=here).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ":(top)", ":(top,exclude)bench/RESULTS.md",
                                # the diagnose benchmark's own per-case output
                                ":(top,exclude)bench/diagnose_cases*.csv"],
                               capture_output=True, text=True, check=False,
                               cwd=here).stdout.strip()
    except OSError:
        return "unknown"
    return (rev or "unknown") + (" (with uncommitted changes)" if dirty else "")


#: the code a benchmark runs: read when the benchmark imports this module, before it runs
REVISION = _revision()


def machine() -> str:
    """CPU model, core count and Python version of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        m = re.search(r"Model name:\s*(.+)", out)
        if m:
            cpu = m.group(1).strip()
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}"


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"


def read_section(name: str) -> str:
    """The text of section ``name`` now in RESULTS.md (between its markers), or ""."""
    begin, end = _markers(name)
    text = RESULTS.read_text() if RESULTS.exists() else ""
    if begin not in text or end not in text:
        return ""
    return text.split(begin, 1)[1].split(end, 1)[0]


def write_section(name: str, body: str) -> None:
    """Replace (or append) the section ``name`` of RESULTS.md with ``body``."""
    begin, end = _markers(name)
    block = (f"{begin}\n{body.rstrip()}\n\nCode revision: {REVISION}. Machine: {machine()}\n"
             f"{end}")
    text = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    if begin in text and end in text:
        pre, rest = text.split(begin, 1)
        _, post = rest.split(end, 1)
        text = pre + block + post
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    RESULTS.write_text(text)


def publish(name: str, body: str, write: bool = True) -> None:
    """Print a benchmark's section and, unless ``write`` is False (``--no-write``), put it
    into RESULTS.md."""
    print(body)
    if write:
        write_section(name, body)
