#!/usr/bin/env python3
"""Prints the top units of a `cargo build --timings` report as a Markdown table.

Usage: deploy/timings-table.py [target/cargo-timings/cargo-timing.html] [N]

Reads the report's UNIT_DATA (one entry per compiled unit: crate, target, start, duration) and
prints the N longest units (default 20), the total time, the number of units and the sum of
all durations (CPU-seconds of rustc, roughly, on the report's job count), so that two builds
can be compared row by row (docs/build-times.md).
"""

import json
import re
import sys

path = sys.argv[1] if len(sys.argv) > 1 else "target/cargo-timings/cargo-timing.html"
top = int(sys.argv[2]) if len(sys.argv) > 2 else 20
try:
    html = open(path, encoding="utf-8").read()
except OSError as e:
    sys.exit(f"timings-table: cannot read {path}: {e}")
match = re.search(r"const UNIT_DATA = (\[.*?\n\]);", html, re.S)
if not match:
    sys.exit(f"timings-table: {path} has no UNIT_DATA (not a cargo --timings report?)")
units = json.loads(match.group(1))
total = re.search(r"<td>Total time:</td><td>([^<]*)</td>", html)
print(f"Total time: {total.group(1) if total else '?'}; {len(units)} units; "
      f"sum of unit durations {sum(u['duration'] for u in units):.0f} s")
print()
print("| unit | target | duration (s) | started at (s) |")
print("|---|---|---|---|")
for u in sorted(units, key=lambda u: u["duration"], reverse=True)[:top]:
    target = u["target"].strip() or "lib"
    print(f"| {u['name']} {u['version']} | {target} | {u['duration']:.1f} | {u['start']:.1f} |")
