"""Benchmark: the longer version of Chapter 4's credit-assignment experiment (issue 10).

Run by ``make bench`` (``.venv/bin/python tests/bench/bench_chapter4.py``; ``--quick`` for a smoke
run). Independent learners on the box-pushing Dec-POMDP (Examples 4.1-4.3) under the global reward,
local rewards, and local rewards with communication, each trained for 200 x 128 episodes on 3 seeds
(``book.chapter4``'s demo uses 60 x 128 on 2), and Dec-Tiger solved exactly up to horizon 5. The
table is printed by the same code as ``python -m book.chapter4``, from these runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from book import chapter4


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    argv = ["--iterations", "200", "--seeds", "3", "--tiger-horizon", "5"]
    if args.quick:
        argv = ["--iterations", "20", "--seeds", "1", "--tiger-horizon", "4"]
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        chapter4.main([*argv, "--out", str(Path(d) / "chapter4.rrd")])
        print(f"\nchapter 4 experiment ({' '.join(argv)}): {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
