#!/usr/bin/env python3
"""Prints the docs/reliability.md results table from the logs fuzz/run_all.sh and the cmin
runs leave in target/fuzz-logs/: per run log (<target>.log, or <target>.crashN.log for a run
that stopped at a crash), the fuzzing time and executions (libFuzzer's `Done N runs in S
second(s)`, `stat::number_of_executed_units`), the last status line's coverage (`cov:`
edges, `ft:` features), whether it crashed, and the coverage of the minimized corpus
(cmin-<target>.txt) and of the committed, size-capped one (cmin2-<target>.txt).
Run from the repository root:  python3 fuzz/summarize.py"""
import pathlib
import re

logs = pathlib.Path("target/fuzz-logs")
print("| target | run | fuzzing time (s) | executions | cov / ft at the end | crashes "
      "| minimized corpus: inputs, edges, features | committed corpus: inputs, bytes, edges, features |")
print("|---|---|---|---|---|---|---|---|")


def merge(path: pathlib.Path) -> str:
    if not path.exists():
        return "–"
    m = re.search(r"MERGE-OUTER: (\d+) new files with (\d+) new features added; (\d+) new coverage edges",
                  path.read_text(errors="replace"))
    return f"{m.group(1)}, {m.group(3)}, {m.group(2)}" if m else "–"


for log in sorted(p for p in logs.glob("*.log") if not p.name.startswith("cmin")):
    text = log.read_text(errors="replace")
    target = log.name.split(".")[0]
    done = re.search(r"Done (\d+) runs in (\d+) second", text)
    status = re.findall(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+)", text, re.M)
    units = re.search(r"stat::number_of_executed_units: (\d+)", text)
    crashed = "deadly signal" in text or "Test unit written" in text
    runs = units.group(1) if units else (status[-1][0] if status else "–")
    secs = done.group(2) if done else ("< 1 (stopped at the crash)" if crashed else "not run to the end")
    cov = f"{status[-1][1]} / {status[-1][2]}" if status else "–"
    corpus = pathlib.Path("fuzz/corpus") / target
    files = [p for p in corpus.iterdir() if p.is_file()] if corpus.is_dir() else []
    committed = merge(logs / f"cmin2-{target}.txt")
    if committed != "–":
        n, edges, ft = committed.split(", ")
        committed = f"{len(files)}, {sum(p.stat().st_size for p in files)} B, {edges}, {ft}"
    if ".crash" in log.name:
        full = committed = "–"
    else:
        full = merge(logs / f"cmin-{target}.txt")
    print(f"| `{target}` | `{log.name}` | {secs} | {runs} | {cov} | {1 if crashed else 0} | {full} | {committed} |")
