#!/usr/bin/env python3
"""Cost at scale (issue 41, part 4): docs/results/scale/cost.json and cost.svg from the scale bench.

    python3 deploy/scale_cost.py CRITERION_DIR OUT_DIR

CRITERION_DIR is the bench's target/criterion: its scale.json (written by
mahppo/benches/scale.rs: parameters, memory, the once-timed update of every case) and
criterion's own estimates (new/benchmark.json and new/estimates.json of each benchmark). Writes
OUT_DIR/cost.json (one row per case, the figures the page quotes), OUT_DIR/cost.md (the table
of them) and OUT_DIR/cost.svg (update seconds against M·K on log-log axes, one line per
configuration, with the slope from m10 to m64). deploy/scale-cost.sh runs the bench, then this. Standard library only.
"""

import json
import math
import pathlib
import sys

CONFIGS = ["paper", "fast", "entity"]
SCENARIOS = ["m3", "m10", "m30", "m64", "dense"]
COLOURS = {"paper": "#1f77b4", "fast": "#ff7f0e", "entity": "#2ca02c"}


def die(message):
    sys.exit(f"scale_cost: error: {message}")


def criterion_means(root):
    """full_id -> mean seconds per iteration, and its throughput elements, from criterion."""
    means = {}
    for bench in root.glob("**/new/benchmark.json"):
        info = json.loads(bench.read_text())
        estimates = json.loads((bench.parent / "estimates.json").read_text())
        elements = (info.get("throughput") or {}).get("Elements")
        means[info["full_id"]] = (estimates["mean"]["point_estimate"] * 1e-9, elements)
    return means


def cpu():
    """lscpu's model name and /proc/cpuinfo's family and model, as the pages name CPUs."""
    fields = {}
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    flags = fields.get("flags", "").split()
    simd = "AVX-512" if "avx512f" in flags else ("AVX2" if "avx2" in flags else "no AVX2")
    return {
        "model_name": fields.get("model name", "unknown"),
        "family": fields.get("cpu family", "?"),
        "model": fields.get("model", "?"),
        "simd": simd,
    }


def slope(rows, config, a="m10", b="m64"):
    """d log(update s) / d log(M·K) from scenario a to b, or None."""
    ra, rb = rows.get(f"{config}/{a}"), rows.get(f"{config}/{b}")
    if not ra or not rb:
        return None
    return math.log(rb["update_s"] / ra["update_s"]) / math.log(rb["pairs"] / ra["pairs"])


def table(criterion):
    record_path = criterion / "scale.json"
    if not record_path.is_file():
        die(f"{record_path} not found: run `cargo bench -p mahppo --bench scale` first")
    record = json.loads(record_path.read_text())
    means = criterion_means(criterion)
    rows = {}
    for name, case in record.items():
        m, k = case["num_uavs"], case["num_users"]
        env = means.get(f"env/{name}")
        act = means.get(f"act/{name}")
        # Criterion's estimate only where this run sampled it (a stale one may be on disk).
        update = means.get(f"update/{name}") if case["samples"] > 1 else None
        if env is None or act is None:
            die(f"criterion has no env/{name} or act/{name}: was the bench cut short?")
        env_slots = env[1] / env[0]
        rows[name] = {
            **case,
            "pairs": m * k,
            "env_slots_per_s": env_slots,
            "agent_steps_per_s": env_slots * m,
            "env_ns_per_slot_per_pair": 1e9 / env_slots / (m * k),
            "act_slots_per_s": act[1] / act[0],
            "update_s": update[0] if update else case["update_s_once"],
            "update_measured": "criterion, 10 samples" if update else "one timed update",
        }
    return rows


def svg(rows, path):
    """Update seconds against M·K, log-log, one polyline per configuration."""
    width, height, left, right, top, bottom = 640, 420, 70, 150, 30, 55
    points = [(r["pairs"], r["update_s"]) for r in rows.values()]
    x0 = math.floor(math.log10(min(p for p, _ in points)))
    x1 = math.ceil(math.log10(max(p for p, _ in points)))
    y0 = math.floor(math.log10(min(s for _, s in points)))
    y1 = math.ceil(math.log10(max(s for _, s in points)))

    def x(v):
        return left + (math.log10(v) - x0) / (x1 - x0) * (width - left - right)

    def y(v):
        return height - bottom - (math.log10(v) - y0) / (y1 - y0) * (height - top - bottom)

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        'font-family="sans-serif" font-size="12">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
    ]
    for e in range(x0, x1 + 1):
        out.append(f'<line x1="{x(10**e):.1f}" y1="{top}" x2="{x(10**e):.1f}" '
                   f'y2="{height - bottom}" stroke="#ddd"/>')
        out.append(f'<text x="{x(10**e):.1f}" y="{height - bottom + 16}" '
                   f'text-anchor="middle">{10**e:g}</text>')
    for e in range(y0, y1 + 1):
        out.append(f'<line x1="{left}" y1="{y(10**e):.1f}" x2="{width - right}" '
                   f'y2="{y(10**e):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{left - 6}" y="{y(10**e) + 4:.1f}" '
                   f'text-anchor="end">{10**e:g}</text>')
    out.append(f'<text x="{(left + width - right) / 2}" y="{height - 12}" '
               'text-anchor="middle">UAV–GU pairs M·K (log)</text>')
    out.append(f'<text x="16" y="{(top + height - bottom) / 2}" text-anchor="middle" '
               f'transform="rotate(-90 16 {(top + height - bottom) / 2})">'
               'one update (s, log)</text>')
    for i, config in enumerate(CONFIGS):
        family = [rows[f"{config}/{s}"] for s in ["m3", "m10", "m30", "m64"]
                  if f"{config}/{s}" in rows]
        colour = COLOURS[config]
        if len(family) > 1:
            line = " ".join(f"{x(r['pairs']):.1f},{y(r['update_s']):.1f}" for r in family)
            out.append(f'<polyline points="{line}" fill="none" stroke="{colour}" '
                       'stroke-width="2"/>')
        for r in family:
            out.append(f'<circle cx="{x(r["pairs"]):.1f}" cy="{y(r["update_s"]):.1f}" r="4" '
                       f'fill="{colour}"/>')
        dense = rows.get(f"{config}/dense")
        if dense:
            cx, cy = x(dense["pairs"]), y(dense["update_s"])
            out.append(f'<rect x="{cx - 4:.1f}" y="{cy - 4:.1f}" width="8" height="8" '
                       f'fill="none" stroke="{colour}" stroke-width="2"/>')
        s = slope(rows, config)
        label = f"{config}" + (f" (slope {s:.2f})" if s is not None else "")
        ly = top + 10 + 18 * i
        out.append(f'<line x1="{width - right + 10}" y1="{ly}" x2="{width - right + 30}" '
                   f'y2="{ly}" stroke="{colour}" stroke-width="2"/>')
        out.append(f'<text x="{width - right + 34}" y="{ly + 4}">{label}</text>')
    ly = top + 10 + 18 * len(CONFIGS)
    out.append(f'<rect x="{width - right + 16}" y="{ly - 4}" width="8" height="8" fill="none" '
               'stroke="black"/>')
    out.append(f'<text x="{width - right + 34}" y="{ly + 4}">dense (N = 10)</text>')
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


def markdown(summary):
    """The table of every case, one row each, in the order of the configurations and scales."""
    c = summary["cpu"]
    lines = [
        "# Cost at scale",
        "",
        "Made by `./deploy/scale-cost.sh` (the criterion bench `mahppo/benches/scale.rs`, then",
        "`deploy/scale_cost.py`) on a 2-core " + f"{c['model_name']} (family {c['family']} model "
        f"{c['model']}, {c['simd']}); every figure of one run of it. Env and act: 8 envs, one",
        "thread; update: 2 threads, of a buffer the policy collected, allocating with the",
        "learner's allocator (mimalloc: learner/src/lib.rs). Updates marked * were",
        "timed once (their first; too slow for criterion's 10 samples); the rest are criterion's",
        "means. Cores busy: the update's CPU time over its wall time (2 = both threads",
        "computing). Peak RSS: the bench process's, while the case built its agent, collected",
        "its buffer and updated. Steal: the share of the machine's CPU time the hypervisor gave",
        "to others while the case ran (/proc/stat); a case's times are slower by about it.",
        "Slices: the samples of a minibatch's micro-batches (`mahppo.micro_batch_pairs`; — for",
        "one pass).",
        "",
        "| config | scale | M·K | parameters | env slots/s | agent-steps/s | act slots/s "
        "| update (s) | slices | cores busy | peak RSS (GiB) | steal |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for config in CONFIGS:
        for scenario in SCENARIOS:
            r = summary["cases"].get(f"{config}/{scenario}")
            if not r:
                continue
            star = "" if r["samples"] > 1 else "*"
            rss = r["peak_rss_bytes"] / 2**30 if r.get("peak_rss_bytes") else float("nan")
            stolen = r.get("cpu_steal_fraction")
            steal = "?" if stolen is None else f"{100 * stolen:.0f}%"
            rows = r.get("micro_batch_rows")
            slices = "—" if rows is None else str(rows)
            lines.append(
                f"| {config} | {scenario} | {r['pairs']} | {r['parameters']:,} "
                f"| {r['env_slots_per_s']:,.0f} | {r['agent_steps_per_s']:,.0f} "
                f"| {r['act_slots_per_s']:,.0f} | {r['update_s']:.3g}{star} | {slices} "
                f"| {r['update_cores_busy']:.2f} | {rss:.2f} | {steal} |")
    lines += ["", "Slope of log(update) against log(M·K) from m10 to m64:"]
    for config, slope_value in summary["slope_m10_m64"].items():
        lines.append(f"* {config}: " + ("not measured" if slope_value is None
                                         else f"{slope_value:.2f}"))
    return "\n".join(lines) + "\n"


def main():
    if len(sys.argv) != 3:
        die("usage: scale_cost.py CRITERION_DIR OUT_DIR")
    criterion, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    rows = table(criterion)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "about": "Written by deploy/scale-cost.sh from mahppo/benches/scale.rs "
                 "(target/criterion/scale.json and criterion's estimates); do not edit.",
        "cpu": cpu(),
        "slope_m10_m64": {c: slope(rows, c) for c in CONFIGS},
        "cases": rows,
        "max_cpu_steal_fraction": max(
            (r["cpu_steal_fraction"] for r in rows.values()
             if r.get("cpu_steal_fraction") is not None), default=None),
    }
    m3 = rows.get("fast/m3")
    dense = rows.get("entity/dense")
    if m3 and dense:
        summary["entity_dense_over_fast_m3"] = dense["update_s"] / m3["update_s"]
    (out / "cost.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    (out / "cost.md").write_text(markdown(summary))
    svg(rows, out / "cost.svg")
    print(f"scale_cost: wrote {out}/cost.json, cost.md and cost.svg ({len(rows)} cases)")


if __name__ == "__main__":
    main()
