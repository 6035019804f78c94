#!/usr/bin/env python3
"""Caps a minimized corpus for committing: keeps the seeds (seed-*), the crash reproducers
(regression-*) and then the smallest other inputs while the total stays under CAP bytes.
The whole corpus is moved to target/fuzz-corpus-full/<target>/ first (kept locally, not
committed). Run `cargo fuzz cmin <target>` after it, so the kept set is minimal again.
Run from the repository root:
    python3 fuzz/trim_corpus.py TARGET [CAP_BYTES]   (default 40000)
"""
import pathlib
import shutil
import sys

target = sys.argv[1]
cap = int(sys.argv[2]) if len(sys.argv) > 2 else 40000
corpus = pathlib.Path("fuzz/corpus") / target
full = pathlib.Path("target/fuzz-corpus-full") / target
if full.exists():
    shutil.rmtree(full)
shutil.copytree(corpus, full)
files = sorted((p for p in corpus.iterdir() if p.is_file()), key=lambda p: (p.stat().st_size, p.name))
keep = [p for p in files if p.name.startswith(("seed-", "regression-"))]
total = sum(p.stat().st_size for p in keep)
for p in files:
    if p in keep:
        continue
    if total + p.stat().st_size > cap:
        p.unlink()
        continue
    total += p.stat().st_size
    keep.append(p)
print(f"{target}: kept {len(keep)} of {len(files)} inputs, {total} bytes (full corpus in {full})")
