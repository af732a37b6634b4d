#!/usr/bin/env python3
"""Writes docs/results/peers.md, peers.json and peers.svg from what deploy/peers.sh left in its
work directory (issue 42, part 4): swarmrl's fast.toml, TorchRL's MAPPO and IPPO (every
configuration of the grid, the best of each chosen on its evaluation during training, never on
the final episodes) and the two heuristics, on the same evaluation episodes.

    python3 deploy/peers_table.py --work runs/peers --out docs/results --episodes 500 \\
        --seed 2027 --minutes 10 --grid "mappo:3e-4 ..."   # copy the data, write the page
    python3 deploy/peers_table.py --out docs/results [--check]  # from docs/results/peers/
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import tomllib
from pathlib import Path

HEURISTICS = ("heuristic-loiter", "heuristic-fair-0.7")
COLOURS = {"swarmrl fast.toml": "#1f77b4", "torchrl-mappo": "#d62728", "torchrl-ippo": "#2ca02c"}


def ci95(std: float, n: int) -> float:
    return 1.96 * std / math.sqrt(n) if n > 1 else 0.0


def rust_eval(path: Path) -> dict:
    s = json.loads((path / "summary.json").read_text())
    m = s["metrics"]
    return {
        "episodes": s["episodes"],
        "seed": s["seed"],
        **{key: {"mean": m[key]["mean"], "ci95": m[key]["ci95"]}
           for key in ("return", "final_fairness", "energy_kj")},
    }


def torchrl_eval(path: Path) -> dict:
    s = json.loads(path.read_text())
    m, n = s["metrics"], s["episodes"]
    return {
        "episodes": n,
        "seed": s["seed"],
        "repairs": s["repairs"],
        **{key: {"mean": m[key]["mean"], "ci95": ci95(m[key]["std"], n)}
           for key in ("return", "final_fairness", "energy_kj")},
    }


def curve_of_swarmrl(metrics: Path) -> dict:
    rows = list(csv.DictReader(metrics.open()))
    points = [(float(r["train_s"]), float(r["eval_return"])) for r in rows
              if r["eval_return"] not in ("", "NaN")]
    last = rows[-1]
    gather = sum(float(r["gather_s"]) for r in rows)
    # Update samples/s in TorchRL's unit (the example's log): agent-steps trained on per second
    # of update, each update's minibatch steps × minibatch × M over its update_s (the run's
    # metrics.csv samples_per_s is the slots gathered per second, another figure).
    config = tomllib.loads((metrics.parent / "config.toml").read_text())
    mahppo, m = config["mahppo"], config["env"]["num_uavs"]
    rates, before = [], 0
    for r in rows:
        transitions, before = int(r["env_steps"]) - before, int(r["env_steps"])
        batch = min(mahppo["minibatch_size"], transitions)
        steps = mahppo["reuse"] * transitions // batch
        rates.append(steps * batch * m / float(r["update_s"]))
    return {
        "points": points,
        "train_s": float(last["train_s"]),
        "episodes": int(float(last["episodes"])),
        # env_steps counts from the run's start.
        "env_steps_per_s": float(last["env_steps"]) / gather if gather else float("nan"),
        "update_samples_per_s": sum(rates) / len(rates),
    }


def curve_of_torchrl(log: Path) -> dict:
    rows = list(csv.DictReader(log.open()))
    points = [(float(r["train_s"]), float(r["eval_return"])) for r in rows
              if r["eval_return"] not in ("", "nan", "NaN")]
    last = rows[-1]
    mean = lambda key: sum(float(r[key]) for r in rows) / len(rows)  # noqa: E731
    return {
        "points": points,
        "train_s": float(last["train_s"]),
        "episodes": sum(int(r["episodes"]) for r in rows),
        "env_steps_per_s": mean("env_steps_per_s"),
        "update_samples_per_s": mean("update_samples_per_s"),
    }


def settle_s(points: list, bar: float):
    """Training seconds at the first evaluation during training above `bar`, or None."""
    return next((t for t, r in points if r > bar), None)


def svg(curves: dict, bars: dict, minutes: float) -> str:
    w, h, left, bottom, top, right = 720, 420, 60, 50, 20, 200
    lo = min([r for c in curves.values() for _, r in c["points"]] + list(bars.values()))
    hi = max([r for c in curves.values() for _, r in c["points"]] + list(bars.values()))
    lo, hi = math.floor(lo), math.ceil(hi)
    t_max = max([minutes * 60] + [t for c in curves.values() for t, _ in c["points"]])
    x = lambda t: left + (w - left - right) * t / t_max  # noqa: E731
    y = lambda r: h - bottom - (h - bottom - top) * (r - lo) / max(hi - lo, 1e-9)  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
           f'font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<line x1="{left}" y1="{h - bottom}" x2="{w - right}" y2="{h - bottom}" stroke="black"/>',
           f'<line x1="{left}" y1="{top}" x2="{left}" y2="{h - bottom}" stroke="black"/>',
           f'<text x="{(left + w - right) / 2}" y="{h - 12}" text-anchor="middle">'
           'training time (min)</text>',
           f'<text x="14" y="{(top + h - bottom) / 2}" text-anchor="middle" '
           f'transform="rotate(-90 14 {(top + h - bottom) / 2})">return, evaluation during '
           'training</text>']
    for minute in range(0, int(t_max / 60) + 1, max(1, int(t_max / 60) // 10 or 1)):
        out.append(f'<text x="{x(minute * 60):.1f}" y="{h - bottom + 16}" '
                   f'text-anchor="middle">{minute}</text>')
    for r in range(lo, hi + 1, max(1, (hi - lo) // 8 or 1)):
        out.append(f'<text x="{left - 6}" y="{y(r) + 4:.1f}" text-anchor="end">{r}</text>')
    legend = 0
    label_y = None  # the heuristics' labels kept a line apart (their returns are close)
    for name, bar in sorted(bars.items(), key=lambda item: -item[1]):
        out.append(f'<line x1="{left}" y1="{y(bar):.1f}" x2="{w - right}" y2="{y(bar):.1f}" '
                   'stroke="gray" stroke-dasharray="4 3"/>')
        label_y = y(bar) + 4 if label_y is None else max(y(bar) + 4, label_y + 14)
        out.append(f'<text x="{w - right + 6}" y="{label_y:.1f}" fill="gray">{name}</text>')
    for name, c in curves.items():
        colour = COLOURS.get(name.split(" lr")[0], "black")
        pts = " ".join(f"{x(t):.1f},{y(r):.1f}" for t, r in c["points"])
        out.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        out.append(f'<text x="{w - right + 6}" y="{top + 14 * legend + 4}" fill="{colour}">'
                   f'{name}</text>')
        legend += 1
    out.append("</svg>")
    return "\n".join(out) + "\n"


def copy_data(work: Path, data: Path, args: argparse.Namespace) -> None:
    """The files the page is made from, from peers.sh's work directory into the committed
    DATA directory (docs/results/peers), with the arguments they were made with."""
    import shutil

    n, seed = args.episodes, args.seed
    if data.exists():
        shutil.rmtree(data)
    names = [*HEURISTICS, "fast-s0"]
    for name in names:
        src = work / "evals" / f"{name}-{seed}-{n}"
        (data / "evals" / src.name).mkdir(parents=True)
        for f in ("summary.json", "episodes.csv"):
            if (src / f).exists():
                shutil.copy(src / f, data / "evals" / src.name / f)
    (data / "fast-s0").mkdir(parents=True)
    for f in ("metrics.csv", "config.toml"):
        shutil.copy(work / "fast-s0" / f, data / "fast-s0" / f)
    for entry in args.grid.split():
        algo, lr = entry.split(":")
        name = f"torchrl-{algo}-{lr}"
        (data / name).mkdir(parents=True)
        for f in ("log.csv", f"eval-{seed}-{n}.json", "policy.pt"):
            shutil.copy(work / name / f, data / name / f)
    shutil.copy(work / "machine.txt", data / "machine.txt")
    (data / "args.json").write_text(json.dumps(
        {"episodes": n, "seed": seed, "minutes": args.minutes, "grid": args.grid}, indent=1) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, default=None,
                   help="peers.sh's work directory: copy its data into OUT/peers first")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episodes", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--minutes", type=float)
    p.add_argument("--grid")
    p.add_argument("--check", action="store_true",
                   help="fail if OUT/peers.md, peers.json or peers.svg is not what OUT/peers gives")
    args = p.parse_args()
    data = args.out / "peers"
    if args.work is not None:
        if None in (args.episodes, args.seed, args.minutes, args.grid):
            p.error("--work needs --episodes, --seed, --minutes and --grid")
        copy_data(args.work, data, args)
    saved = json.loads((data / "args.json").read_text())
    for key, value in saved.items():
        setattr(args, key, value)
    work, n, seed = data, args.episodes, args.seed
    pages = build(work, n, seed, args)
    if args.check:
        stale = [name for name, text in pages.items()
                 if not (args.out / name).exists() or (args.out / name).read_text() != text]
        if stale:
            raise SystemExit(f"peers_table: {', '.join(stale)} in {args.out} not what {data} "
                             "gives; run python3 deploy/peers_table.py --out " + str(args.out))
        print(f"peers_table: {args.out}/peers.md, peers.json and peers.svg are up to date")
        return
    args.out.mkdir(parents=True, exist_ok=True)
    for name, text in pages.items():
        (args.out / name).write_text(text)


def build(work: Path, n: int, seed: int, args: argparse.Namespace) -> dict:
    """peers.md, peers.json and peers.svg, as texts."""
    evals = {name: rust_eval(work / "evals" / f"{name}-{seed}-{n}") for name in HEURISTICS}
    bar = {name: e["return"]["mean"] for name, e in evals.items()}
    both = max(bar.values())
    trainers = {"swarmrl fast.toml": {
        "eval": rust_eval(work / "evals" / f"fast-s0-{seed}-{n}"),
        "curve": curve_of_swarmrl(work / "fast-s0" / "metrics.csv"),
    }}
    for entry in args.grid.split():
        algo, lr = entry.split(":")
        d = work / f"torchrl-{algo}-{lr}"
        trainers[f"torchrl-{algo} lr {lr}"] = {
            "eval": torchrl_eval(d / f"eval-{seed}-{n}.json"),
            "curve": curve_of_torchrl(d / "log.csv"),
            "algo": algo,
            "lr": float(lr),
        }
    # The best configuration of each TorchRL trainer: the highest last evaluation during
    # training (held-out episodes of seed 1), never the final episodes below.
    best = {}
    for name, t in trainers.items():
        if "algo" not in t or not t["curve"]["points"]:
            continue
        score = t["curve"]["points"][-1][1]
        if t["algo"] not in best or score > best[t["algo"]][1]:
            best[t["algo"]] = (name, score)
    chosen = {"swarmrl fast.toml"} | {name for name, _ in best.values()}
    for name, t in trainers.items():
        t["settle_s"] = settle_s(t["curve"]["points"], both)
        t["chosen"] = name in chosen

    machine = (work / "machine.txt").read_text().strip() if (work / "machine.txt").exists() else ""
    table = ["| | training | return (95%) | final fairness | energy (kJ) | above both "
             "heuristics after | env steps/s | update samples/s |", "|---|---|---|---|---|---|---|---|"]

    def cell(e, key, digits):
        return f"{e[key]['mean']:.{digits}f} ± {e[key]['ci95']:.{digits}f}"

    for name, t in trainers.items():
        c, e = t["curve"], t["eval"]
        settle = "never" if t["settle_s"] is None else f"{t['settle_s'] / 60:.1f} min"
        label = f"**{name}**" if t["chosen"] else name
        table.append(f"| {label} | {c['train_s'] / 60:.1f} min, {c['episodes']} episodes | "
                     f"{cell(e, 'return', 2)} | {cell(e, 'final_fairness', 3)} | "
                     f"{cell(e, 'energy_kj', 1)} | {settle} | {c['env_steps_per_s']:.0f} | "
                     f"{c['update_samples_per_s']:.0f} |")
    for name, e in evals.items():
        table.append(f"| {name} | — | {cell(e, 'return', 2)} | {cell(e, 'final_fairness', 3)} | "
                     f"{cell(e, 'energy_kj', 1)} | — | — | — |")

    sw = trainers["swarmrl fast.toml"]["settle_s"]
    lines = []
    for algo, (name, _) in sorted(best.items()):
        s = trainers[name]["settle_s"]
        if sw is None:
            lines.append(f"* swarmrl never cleared both heuristics in its training; {name} "
                         + ("did not either." if s is None else f"did after {s / 60:.1f} min."))
        elif s is None:
            lines.append(f"* {name} did not clear both heuristics in its "
                         f"{trainers[name]['curve']['train_s'] / 60:.1f} min of training; "
                         f"swarmrl did after {sw / 60:.1f} min (a factor of more than "
                         f"{trainers[name]['curve']['train_s'] / sw:.1f}).")
        else:
            lines.append(f"* {name} cleared both heuristics after {s / 60:.1f} min, swarmrl "
                         f"after {sw / 60:.1f} min: {s / sw:.1f}× {'later' if s > sw else 'sooner'}.")
        for key, better in (("return", max), ("final_fairness", max), ("energy_kj", min)):
            a, b = trainers[name]["eval"][key]["mean"], trainers["swarmrl fast.toml"]["eval"][key]["mean"]
            if better(a, b) == a and a != b:
                lines.append(f"  * TorchRL wins on {key}: {a:.3f} against swarmrl's {b:.3f}.")
        for key, label in (("env_steps_per_s", "env steps/s"),
                           ("update_samples_per_s", "update samples/s")):
            a, b = trainers[name]["curve"][key], trainers["swarmrl fast.toml"]["curve"][key]
            if a > b:
                lines.append(f"  * TorchRL wins on {label}: {a:.0f} against swarmrl's {b:.0f}.")

    page_svg = svg({k: t["curve"] for k, t in trainers.items() if t["chosen"]}, bar, args.minutes)
    text = [
        "# swarmrl beside TorchRL's multi-agent PPO",
        "",
        "<!-- Written by deploy/peers_table.py from docs/results/peers/ (deploy/peers.sh); "
        "results.sh --check makes it again. -->",
        "",
        f"Made by `./deploy/peers.sh --minutes {args.minutes:g} --episodes {n} --seed {seed} "
        f"--grid '{args.grid}'` "
        f"on one machine, one training at a time ({machine}). The "
        "paper's scenario; every trainer has training seed 0 and "
        f"{args.minutes:g} minutes of training; the returns are the policy's mode on the same "
        f"{n} episodes of evaluation seed {seed} (`eval` / `swarmrl.evaluate`), means with 95% "
        "intervals. \"Above both heuristics after\" is the training time at the first "
        "evaluation during training (64 held-out episodes) above both heuristics' return here. "
        "TorchRL configurations in bold are each trainer's best, chosen on its last evaluation "
        "during training; every configuration tried is listed. The data, the TorchRL policies "
        "(`policy.pt`) and swarmrl's run are in [peers/](peers/).",
        "",
        *table,
        "",
        *lines,
        "",
        "How to read it: TorchRL's trainers are its multi-agent PPO tutorial's "
        "(`python/examples/torchrl_mappo.py`: one env through `PettingZooWrapper`, a "
        "`Collector`, 6000 frames per batch, 30 epochs), with each agent's assignment sampled "
        "independently (conflicts idled by the env, eq. 33) where swarmrl samples them in "
        "sequence under the mask. The env steps per second differ by two orders of magnitude "
        "(TorchRL's collector steps the Python env one slot at a time, swarmrl's actors step "
        "Rust shards), so in the same time TorchRL trains on far fewer episodes (the second "
        "column); "
        "TorchRL's `ParallelEnv` (several env processes) and swarmrl's `VecEnv` behind a TorchRL "
        "wrapper were not tried. The search is the grid's learning rates, every other "
        "hyperparameter the example's defaults (the tutorial's, with γ = λ = 0.95); a best "
        "chosen on the 64-episode evaluation during training may be below another "
        "configuration on the 500 episodes, and the page shows both. `peers.sh` keeps every "
        "finished step, so its rows may come from more than one invocation of it on the same "
        "machine. The energies are per episode, at the returns of their rows. Env steps/s: env "
        "slots collected per second of collection; update samples/s: agent-steps trained on "
        "per second of update (minibatch passes × samples × M, every epoch counted).",
        "",
        "![return during training against training time](peers.svg)",
        "",
    ]
    return {
        "peers.md": "\n".join(text),
        "peers.json": json.dumps({"episodes": n, "seed": seed, "minutes": args.minutes,
                                  "machine": machine, "heuristics": evals,
                                  "trainers": trainers}, indent=1) + "\n",
        "peers.svg": page_svg,
    }


if __name__ == "__main__":
    main()
