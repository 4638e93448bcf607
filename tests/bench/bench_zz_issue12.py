"""Issue 12's summary table, printed last by ``make bench`` (bench files run in sorted order).

Reads the rows the earlier benchmarks of this run wrote — ``runs/bench/flocking_issue12.json``
(tests/bench/bench_flocking.py) and ``runs/bench/pgm_issue12.json`` (tests/bench/bench_pgm.py) —
and prints them in the issue's form, naming any row that is missing (its benchmark did not run or
failed). Each row is a dict with ``measure``, ``ours``, ``reference``, ``ratio``, ``aim`` and
``met``; rows written with numbers only (``ours_ms``, ``reference_ms``, a numeric ``aim`` meaning
"ratio >= aim") are shown in the same form. Run alone: ``.venv/bin/python
tests/bench/bench_zz_issue12.py``.
"""

from __future__ import annotations

import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SOURCES = {
    "runs/bench/flocking_issue12.json": "tests/bench/bench_flocking.py",
    "runs/bench/pgm_issue12.json": "tests/bench/bench_pgm.py",
}
# The rows, in its order: (file, words the row's measure starts with).
EXPECTED = [
    ("runs/bench/flocking_issue12.json", "FlockingEnv simple, 10 robots / 10 obstacles, 1024 envs"),
    ("runs/bench/flocking_issue12.json", "same, 4096 envs"),
    ("runs/bench/flocking_issue12.json", "same, 64 envs"),
    ("runs/bench/flocking_issue12.json", "FlockingEnv, 30 / 50, 1024 envs"),
    ("runs/bench/flocking_issue12.json", "8192 envs x 10 robots, per step: simple vs Gibbs"),
    ("runs/bench/pgm_issue12.json", "8x8 Ising, 64 single-variable queries"),
    ("runs/bench/pgm_issue12.json", "same through `GibbsDistribution.marginal`"),
]


def normalise(row: dict) -> dict:
    """A row in the common form; numeric pgm-style rows get their text cells."""
    out = dict(row)
    if "ours" not in out and "ours_ms" in out:
        out["ours"] = f"{out['ours_ms']:.1f} ms"
    if "reference" not in out and "reference_ms" in out:
        out["reference"] = f"{out['reference_ms']:.1f} ms"
    aim = out.get("aim")
    if isinstance(aim, int | float):
        if "met" not in out:
            out["met"] = bool(out["ratio"] >= aim)
        out["aim"] = f">= {aim:g}x"
    return out


def ratio_cell(row: dict) -> str:
    r = row.get("ratio")
    if not isinstance(r, int | float):
        return str(r)
    cell = f"{r:.2f}x" if r < 10 else f"{r:.1f}x"
    if "memory_ratio" in row:
        cell = f"time {cell}, memory {row['memory_ratio']:.2f}x"
    return cell


def load(path: str) -> list[dict] | None:
    full = os.path.join(ROOT, path)
    if not os.path.exists(full):
        return None
    with open(full) as f:
        return [normalise(r) for r in json.load(f)]


def table(files: dict[str, list[dict] | None]) -> tuple[list[str], list[str]]:
    """The table's lines and the descriptions of the missing rows."""
    lines = ["| measure | ours | reference | ratio now | aim | met? |", "|---|---|---|---|---|---|"]
    missing = []
    for path, start in EXPECTED:
        rows = files.get(path) or []
        row = next((r for r in rows if r.get("measure", "").startswith(start)), None)
        if row is None:
            why = "file missing" if files.get(path) is None else "row missing"
            missing.append(f"{start} ... ({why}: run {SOURCES[path]})")
            continue
        met = "yes" if row.get("met") else "NO"
        lines.append(
            f"| {row['measure']} | {row.get('ours', '?')} | {row.get('reference', '?')} | "
            f"{ratio_cell(row)} | {row.get('aim', '?')} | {met} |"
        )
    return lines, missing


def main() -> int:
    files = {path: load(path) for path in SOURCES}
    lines, missing = table(files)
    print("Issue 12: the whole table, from this run's JSON files")
    for path in SOURCES:
        full = os.path.join(ROOT, path)
        if os.path.exists(full):
            when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(os.path.getmtime(full)))
            print(f"  {path}: written {when}")
    print("\n".join(lines))
    if missing:
        print(f"{len(missing)} row(s) missing:")
        for m in missing:
            print(f"  - {m}")
    else:
        print("all 7 rows present")
    return 0


if __name__ == "__main__":
    sys.exit(main())
