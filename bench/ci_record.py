"""Record a `.ci/run` from a clean clone in bench/RESULTS.md (section ``ci``), so the
README's test-suite figures have a record behind them.

    (time .ci/run) > ci.log 2>&1      # in a fresh clone of the commit to record
    python bench/ci_record.py ci.log --revision <commit> [--note "what else ran"]

It reads pytest's summary line ("N passed in S s") and bash's ``time`` output (real,
user, sys) from the log; a log without both is refused.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import write_section


def parse(text: str) -> dict[str, float | str]:
    summary = re.findall(r"=+ (.*?) in ([0-9.]+)s", text)
    times = {k: 60 * float(m) + float(s)
             for k, m, s in re.findall(r"^(real|user|sys)\s+(\d+)m([0-9.]+)s$", text, re.M)}
    if not summary or "real" not in times:
        raise SystemExit("ci_record: the log has no pytest summary line or no `time` output")
    outcome, seconds = summary[-1]
    return {"outcome": outcome, "tests_s": float(seconds), **times}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--revision", required=True, help="the commit the clean clone was at")
    ap.add_argument("--note", default="", help="what else the machine was doing")
    args = ap.parse_args(argv)
    r = parse(args.log.read_text(errors="replace"))
    body = "\n".join([
        "## ci: `.ci/run` from a clean clone",
        "",
        f"Commit `{args.revision}` (the clone's, not this file's). Venv, install and build "
        f"from PyPI, ruff, clang-format, then the README's test command "
        f"(`pytest -n auto --dist loadfile`): **{r['outcome']}** in "
        f"{r['tests_s'] / 60:.1f} min; `.ci/run` **{r['real'] / 60:.1f} min end to end** "
        f"({(r['user'] + r['sys']) / 60:.1f} min of CPU). {args.note}".rstrip(),
    ])
    write_section("ci", body)
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
