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
    return f"{cpu_name()}, {os.cpu_count()} logical cores, Python {platform.python_version()}"


def on_machine(md: str) -> str:
    """``md`` with this machine named at the end of its first line, the heading: how a
    second machine's section is told from the first."""
    head, _, rest = md.partition("\n")
    return f"{head}, on {cpu_name()}\n{rest}"


def cpu_name() -> str:
    """The CPU model with its family, model number and widest vector unit."""
    cpu = platform.processor() or platform.machine()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        m = re.search(r"Model name:\s*(.+)", out)
        if m:
            cpu = m.group(1).strip()
    except OSError:
        pass
    return f"{cpu}{_cpu_detail()}"


def _cpu_detail() -> str:
    """The CPU family and model and the widest vector unit, from /proc/cpuinfo: lscpu
    names machines of different generations alike ("AMD EPYC" for a Zen 3 without
    AVX-512 and a Zen 5 with it), and the kernel's speed differs between them by 2-3x."""
    try:
        info = Path("/proc/cpuinfo").read_text().split("\n\n", 1)[0]
    except OSError:
        return ""
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = set(fields.get("flags", "").split())
    simd = "AVX-512" if "avx512f" in flags else ("AVX2" if "avx2" in flags else "no AVX2")
    fam, model = fields.get("cpu family"), fields.get("model")
    return f" (family {fam}, model {model}, {simd})" if fam and model else f" ({simd})"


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
