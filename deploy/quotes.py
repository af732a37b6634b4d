#!/usr/bin/env python3
"""Checks (or rewrites) every figure a page quotes against the committed data it comes from.

    deploy/quotes.py --check FILE...   fail, naming file:line, the quote and the source's value,
                                       where a quoted figure disagrees with its source at its
                                       printed precision, where a source is missing, or where
                                       an interval (a ± b) has no source at all
    deploy/quotes.py --write FILE...   rewrite each sourced figure from its source, keeping its
                                       printed precision (then --check passes)

A quoted figure is followed by a marker naming its source, an HTML comment that renders as
nothing: `21.33 ± 0.56<!--q eval:fast/evals/fast-s0-seed7-500:return -->`. The figure is the
number (or `mean ± half-width`) right before the marker, on its line; a trailing `%` is part of
it. Sources, paths relative to the page's own directory:

    eval:DIR:METRIC       DIR/summary.json: metrics.METRIC.mean (and .ci95 for `a ± b`)
    eval:DIR:KEY          DIR/summary.json's top-level number KEY (seed, episodes, ...)
    json:FILE:A.B.C       any number in a JSON file (dots go into objects, integers into arrays)
    csv:FILE:COLUMN:ROW   a CSV cell: ROW = first, last, max, min, or a 0-based data row
                          (first / last: the first / last row whose cell is a number)

    pooled:A+B:METRIC     mean ± 95% CI of METRIC over the episodes.csv of A, B, ... together
    averaged:A+B:METRIC   mean ± 95% CI of A, B, ... averaged per episode (same episodes)
    paired:A+B:C:METRIC   mean ± 95% CI of (A, B, ... averaged per episode) − C, episode by
                          episode (same evaluation seed and episodes; deploy/paired.py)
    wins:A+B:C:METRIC     how many episodes that difference is > 0
    settle:RUN:EVAL:COL   COL of RUN/metrics.csv at the first evaluation during training after
                          which every one stays above EVAL's upper 95% bound of the return

Sources joined by ` / `, ` - ` and ` + ` (applied left to right) quote what they compute; a figure printed with
`%` is 100 × its source (`74.5%` of `A / B`); ` * F` after a source scales it. `METRIC.ci95`
quotes a half-width alone, `METRIC.std` a standard deviation.
"""

import csv
import json
import math
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from paired import mean_ci  # noqa: E402  the mean and 1.96 standard errors, as eval computes

MARKER = re.compile(r"<!--q\s+(.*?)\s*-->")
NUMBER = r"[+\-−]?\d+(?:\.\d+)?"
# The figure right before a marker: `a ± b`, or one number, maybe with a `%`.
PAIR_BEFORE = re.compile(rf"({NUMBER})(\s*±\s*)({NUMBER})(%?)$")
ONE_BEFORE = re.compile(rf"({NUMBER})(%?)$")
# An interval with no marker after it (the coverage check).
INTERVAL = re.compile(rf"\d(?:\.\d+)?\s*±\s*\d+(?:\.\d+)?%?")


class SourceError(Exception):
    pass


def read_json(path):
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise SourceError(f"{path}: {e.strerror}")
    except json.JSONDecodeError as e:
        raise SourceError(f"{path}: not JSON ({e})")


def number(value, what):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SourceError(f"{what} is {value!r}, not a number")
    return float(value)


def walk(value, dotted, what):
    for part in dotted.split("."):
        if isinstance(value, list) and part.lstrip("-").isdigit():
            try:
                value = value[int(part)]
            except IndexError:
                raise SourceError(f"{what}: no element {part}")
        elif isinstance(value, dict) and part in value:
            value = value[part]
        else:
            raise SourceError(f"{what}: no `{part}` in {dotted}")
    return value


def csv_rows(path):
    try:
        with path.open(newline="") as f:
            return list(csv.DictReader(f))
    except OSError as e:
        raise SourceError(f"{path}: {e.strerror}")


def finite(text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def episodes(directory, metric):
    rows = csv_rows(directory / "episodes.csv")
    if not rows or metric not in rows[0]:
        raise SourceError(f"{directory}/episodes.csv: no column `{metric}`")
    return [float(r[metric]) for r in rows]


def csv_cell(path, column, row):
    rows = csv_rows(path)
    if not rows or column not in rows[0]:
        raise SourceError(f"{path}: no column `{column}`")

    def value(r):
        return finite(r[column])

    cells = [v for v in (value(r) for r in rows) if v is not None]
    if not cells:
        raise SourceError(f"{path}: column `{column}` holds no number")
    if row == "first":
        return cells[0]
    if row == "last":
        return cells[-1]
    if row == "max":
        return max(cells)
    if row == "min":
        return min(cells)
    if row.isdigit() and int(row) < len(rows):
        v = value(rows[int(row)])
        if v is None:
            raise SourceError(f"{path}: row {row}'s `{column}` is not a number")
        return v
    raise SourceError(f"{path}: no row `{row}`")


def source(spec, base):
    """(value, half-width or None) of one source."""
    scale = 1.0
    if " * " in spec:
        spec, factor = spec.rsplit(" * ", 1)
        scale = float(factor)
    kind, _, rest = spec.partition(":")
    if kind == "eval":
        directory, _, name = rest.rpartition(":")
        summary = read_json(base / directory / "summary.json")
        what = f"{directory}/summary.json"
        metric, _, field = name.partition(".")
        if metric in summary.get("metrics", {}):
            stats = summary["metrics"][metric]
            if field:
                return scale * number(stats.get(field), f"{what}: metrics.{name}"), None
            mean = number(stats.get("mean"), f"{what}: metrics.{metric}.mean")
            ci = number(stats.get("ci95"), f"{what}: metrics.{metric}.ci95")
            return scale * mean, scale * ci
        if name in summary:
            return scale * number(summary[name], f"{what}: {name}"), None
        raise SourceError(f"{what}: no metric or key `{name}`")
    if kind == "json":
        file, _, dotted = rest.rpartition(":")
        value = walk(read_json(base / file), dotted, file)
        return scale * number(value, f"{file}: {dotted}"), None
    if kind == "csv":
        parts = rest.split(":")
        if len(parts) != 3:
            raise SourceError(f"`{spec}`: csv:FILE:COLUMN:ROW")
        return scale * csv_cell(base / parts[0], parts[1], parts[2]), None
    if kind == "averaged":
        # averaged:A+B:METRIC: A, B, ... (say, training seeds on the same evaluation episodes)
        # averaged per episode, then mean ± 95% CI over the episodes.
        parts = rest.split(":")
        if len(parts) != 2:
            raise SourceError(f"`{spec}`: averaged:A+B:METRIC")
        columns = [episodes(base / d, parts[1]) for d in parts[0].split("+")]
        if len({len(c) for c in columns}) != 1:
            raise SourceError(f"`{spec}`: the evaluations have different episode counts")
        averaged = [sum(v) / len(v) for v in zip(*columns)]
        return tuple(scale * v for v in mean_ci(averaged))
    if kind in ("pooled", "paired", "wins"):
        # pooled:A+B:METRIC; paired:A+B:C:METRIC (A, B averaged per episode, minus C); wins
        # likewise: the episodes where that difference is > 0.
        parts = rest.split(":")
        dirs, metric = parts[0].split("+"), parts[-1]
        columns = [episodes(base / d, metric) for d in dirs]
        if kind == "pooled" and len(parts) == 2:
            return tuple(scale * v for v in mean_ci([v for c in columns for v in c]))
        if kind != "pooled" and len(parts) == 3:
            other = episodes(base / parts[1], metric)
            for d, c in zip(dirs, columns):
                if len(c) != len(other):
                    raise SourceError(f"{d} has {len(c)} episodes, {parts[1]} {len(other)}")
            diff = [sum(v) / len(v) - o for v, o in zip(zip(*columns), other)]
            if kind == "wins":
                return float(sum(d > 0 for d in diff)), None
            return tuple(scale * v for v in mean_ci(diff))
        raise SourceError(f"`{spec}`: pooled:A+B:METRIC, paired:A+B:C:METRIC, wins:A:C:METRIC")
    if kind == "settle":
        # settle:RUN_DIR:REFERENCE_EVAL:COLUMN: COLUMN of the run's metrics.csv at its first
        # evaluation during training after which every evaluation's return stays above the
        # reference evaluation's upper 95% bound (the time to heuristic).
        parts = rest.split(":")
        if len(parts) != 3:
            raise SourceError(f"`{spec}`: settle:RUN_DIR:REFERENCE_EVAL:COLUMN")
        run, reference, column = parts
        summary = read_json(base / reference / "summary.json")
        stats = walk(summary, "metrics.return", f"{reference}/summary.json")
        bar = number(stats.get("mean"), "mean") + number(stats.get("ci95"), "ci95")
        rows = csv_rows(base / run / "metrics.csv")
        evaluated = [r for r in rows if finite(r.get("eval_return")) is not None]
        settled = None
        for r in reversed(evaluated):
            if finite(r["eval_return"]) > bar:
                settled = r
            else:
                break
        if settled is None:
            raise SourceError(f"{run}: its last evaluation is not above {bar:.4f}")
        value = finite(settled.get(column))
        if value is None:
            raise SourceError(f"{run}/metrics.csv: no number in `{column}`")
        return scale * value, None
    raise SourceError(
        f"`{spec}`: a source is eval:, json:, csv:, pooled:, averaged:, paired:, wins: or settle:"
    )


def evaluate(expression, base):
    """A source, or sources joined by ` + `, ` - ` and ` / `, applied left to right."""
    parts = re.split(r" ([+\-/]) ", expression)
    if len(parts) == 1:
        return source(expression, base)
    value, _ = source(parts[0].strip(), base)
    for op, spec in zip(parts[1::2], parts[2::2]):
        other, _ = source(spec.strip(), base)
        if op == "/":
            if other == 0:
                raise SourceError(f"`{expression}`: division by zero")
            value /= other
        else:
            value = value + other if op == "+" else value - other
    return value, None


def decimals(text):
    return len(text.split(".")[1]) if "." in text else 0


def formatted(value, like):
    """`value` printed as `like` is: its decimals, and a sign if `like` has one."""
    d = decimals(like)
    text = f"{value:.{d}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")  # no -0.00
    signed = like[0] in "+-−"
    if signed and not text.startswith("-"):
        text = "+" + text
    if like[0] in "+−":
        text = text.replace("-", "−", 1)  # the typographic minus of a signed figure
    return text


def same(printed, value):
    return formatted(value, printed).replace("−", "-") == printed.replace("−", "-")


def check_line(path, number_of_line, line):
    """Problems of one line, and the line rewritten from its sources."""
    problems = []
    out, pos = [], 0
    for m in MARKER.finditer(line):
        before = line[pos:m.start()]
        where = f"{path}:{number_of_line}"
        expression = m.group(1)
        try:
            value, ci = evaluate(expression, path.parent)
        except (SourceError, ValueError) as e:
            problems.append(f"{where}: the source of a figure: {e}")
            out.append(before + m.group(0))
            pos = m.end()
            continue
        core = before.rstrip()
        tail = before[len(core):]
        pair = PAIR_BEFORE.search(core)
        one = ONE_BEFORE.search(core)
        if pair and ci is not None:
            mean_text, sep, ci_text, pct = pair.groups()
            scale = 100.0 if pct else 1.0
            new = (
                formatted(scale * value, mean_text) + sep + formatted(scale * ci, ci_text) + pct
            )
            if not (same(mean_text, scale * value) and same(ci_text, scale * ci)):
                problems.append(
                    f"{where}: quotes {mean_text} ± {ci_text}{pct}, but {expression} gives {new}"
                )
            before = core[: pair.start()] + new + tail
        elif one:
            text, pct = one.groups()
            scale = 100.0 if pct else 1.0
            new = formatted(scale * value, text) + pct
            if not same(text, scale * value):
                problems.append(f"{where}: quotes {text}{pct}, but {expression} gives {new}")
            before = core[: one.start()] + new + tail
        else:
            problems.append(f"{where}: a marker with no figure right before it: {m.group(0)}")
        out.append(before + m.group(0))
        pos = m.end()
    out.append(line[pos:])
    rewritten = "".join(out)
    # Coverage: an interval not followed by a marker quotes nothing checkable.
    for m in INTERVAL.finditer(line):
        if not re.match(r"\s*<!--q\s", line[m.end():]):
            problems.append(
                f"{path}:{number_of_line}: the interval `{m.group(0)}` has no source "
                "(add <!--q SOURCE --> after it, see deploy/quotes.py)"
            )
    return problems, rewritten


def run(paths, write):
    problems, markers = [], 0
    for path in paths:
        try:
            lines = path.read_text().split("\n")
        except OSError as e:
            problems.append(f"{path}: {e.strerror}")
            continue
        new_lines, fence = [], False
        for i, line in enumerate(lines, start=1):
            if line.startswith("```"):
                fence = not fence
            if fence:
                new_lines.append(line)
                continue
            markers += len(MARKER.findall(line))
            found, rewritten = check_line(path, i, line)
            problems += found
            new_lines.append(rewritten)
        if write:
            path.write_text("\n".join(new_lines))
    return problems, markers


def main(argv):
    if len(argv) < 2 or argv[0] not in ("--check", "--write"):
        print(__doc__.strip().split("\n\n")[0], file=sys.stderr)
        return 2
    write = argv[0] == "--write"
    paths = [Path(p) for p in argv[1:]]
    problems, markers = run(paths, write)
    if write:
        # What is left after rewriting: missing sources and unsourced intervals.
        problems, markers = run(paths, False)
    for p in problems:
        print(f"quotes: {p}", file=sys.stderr)
    print(
        f"quotes: {markers} sourced figures in {len(paths)} files, {len(problems)} problems",
        file=sys.stderr,
    )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
