#!/usr/bin/env python3
"""Prints the docs/reliability.md results table from libFuzzer logs (target/fuzz-logs/*.log,
as fuzz/run_all.sh writes them). Run from the repository root:
    python3 fuzz/summarize.py [LOG…]
Per log: fuzzing time and executions (libFuzzer's `Done N runs in S second(s)`), the last
status line's coverage (`cov:` edges, `ft:` features, corpus size), and whether it crashed."""
import pathlib
import re
import sys

logs = [pathlib.Path(p) for p in sys.argv[1:]] or sorted(pathlib.Path("target/fuzz-logs").glob("*.log"))
print("| target | log | fuzzing time (s) | executions | cov | ft | corpus at the end | crashes |")
print("|---|---|---|---|---|---|---|---|")
for log in logs:
    text = log.read_text(errors="replace")
    done = re.search(r"Done (\d+) runs in (\d+) second", text)
    status = re.findall(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\S+)", text, re.M)
    crashed = "deadly signal" in text or "Test unit written" in text
    units = re.search(r"stat::number_of_executed_units: (\d+)", text)
    runs = units.group(1) if units else (status[-1][0] if status else "?")
    secs = done.group(2) if done else ("stopped at the crash" if crashed else "running")
    cov, ft, corp = status[-1][1:] if status else ("?", "?", "?")
    target = log.stem.split(".")[0]
    print(f"| `{target}` | `{log.name}` | {secs} | {runs} | {cov} | {ft} | {corp} | {'1 (see below)' if crashed else 0} |")
