"""Run the Blender case files (tests/blender/case_*.py) in chosen Blender lines, each against
the zip built for its Python, in the line's bpy-only environment (tools/blender_env.py):

    python tools/blender_tests.py --line 4.2 --line 5.3        # the lines CI runs
    python tools/blender_tests.py --all                         # every line of tools/blender_lines.py
    python tools/blender_tests.py --line 5.0 --case case_render -- -k cube   # one file; pytest options

Builds the zips first (tools/build_extension.py), makes a missing environment on the way, runs
each case file in a process of its own, prints one line per (line, case) and then the output of
every failing one; exits 1 when any failed.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import blender_env
import build_extension
from blender_lines import LINES, line, selected


def case_files(names: list[str]) -> list[Path]:
    every = sorted(blender_env.CASES.glob("case_*.py"))
    if not names:
        return every
    chosen = [case for case in every if case.stem in names]
    if missing := set(names) - {case.stem for case in chosen}:
        raise SystemExit(f"no case file {', '.join(sorted(missing))}; known: {', '.join(c.stem for c in every)}")
    return chosen


def pytest_summary(output: str) -> str:
    """pytest's closing count ("3 passed, 1 failed in 9 s"), and how the process ended when not 0."""
    lines = output.strip().splitlines()
    counts = [text.strip("= ") for text in lines if re.search(r"\d+ (passed|failed|error)", text)]
    ending = [text for text in lines[-3:] if text.startswith(("exit status", "timed out"))]
    return "; ".join(counts[-1:] + ending) or (lines[-1] if lines else "(no output)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--line", action="append", default=[], help="a Blender line (repeatable): "
                        + ", ".join(known.name for known in LINES))
    parser.add_argument("--all", action="store_true", help="every line")
    parser.add_argument("--case", action="append", default=[], help="a case file's name, e.g. case_render "
                        "(repeatable; default all)")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds per case file")
    parser.add_argument("pytest_args", nargs="*", help="after --: options for pytest")
    args = parser.parse_args(argv)
    lines = selected("all") if args.all else tuple(line(name) for name in args.line) or selected()
    cases = case_files(args.case)
    zips = build_extension.build(check=False)
    failed = []
    with tempfile.TemporaryDirectory(prefix="volray-lines-") as scratch:
        for known in lines:
            for case in cases:
                start = time.monotonic()
                try:
                    result = blender_env.run_case(known, case, zips[known.python], Path(scratch) / known.name / case.stem,
                                                  *args.pytest_args, timeout=args.timeout)
                    output = blender_env.without_noise(result.stdout + result.stderr)
                    ok = result.returncode == 0
                    if not ok:  # a crash at exit leaves pytest's own summary saying "passed"
                        output += f"\nexit status {result.returncode}"
                except subprocess.TimeoutExpired as timed_out:
                    output = f"timed out after {args.timeout:.0f} s\n" + blender_env.without_noise(
                        (timed_out.stdout or b"").decode(errors="replace") if isinstance(timed_out.stdout, bytes)
                        else timed_out.stdout or "")
                    ok = False
                summary = pytest_summary(output)
                print(f"{known.name:>4} {known.bpy:<7} {case.stem:<16} {'ok  ' if ok else 'FAIL'} "
                      f"{time.monotonic() - start:6.0f} s  {summary}", flush=True)
                if not ok:
                    failed.append((known, case, output))
    for known, case, output in failed:
        print(f"\n===== {known.name} (bpy {known.bpy}) {case.stem} =====\n{output}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
