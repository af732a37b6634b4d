#!/usr/bin/env python3
"""Writes finetune.md (stdout) and finetune.json (beside it) for deploy/finetune.sh.

The fine-tune of the m3 policy at m10 against training at m10 from scratch (issue 41, part 6),
from the committed data in --out (default docs/results/scale):
  runs/entity-m3-ft-m10/metrics.csv   the m3 run's rows, then the fine-tune's at m10
  runs/entity-m10-s0-eval5/metrics.csv from scratch at m10, evaluated every 5 updates
  runs/entity-m10-s0/metrics.csv      transfer.sh's run of the same training (eval every 50)
  evals/<policy>-m10-SEED-EPISODES/   500-episode evaluations at m10 (transfer.sh's, and the
                                      fine-tuned policy's)

Time to the heuristics: training seconds (the runs' `train_s`, evaluation left out) at m10
until the 64-episode evaluation during training clears both heuristics' upper 95% bounds on
the 500 evaluation episodes, and stays above for the rest of the run (deploy/study.sh's rule).
"""

import argparse
import csv
import json
import os
import sys

LEARNING = ["update", "policy_version", "env_steps", "episodes", "mean_return",
            "mean_final_fairness", "mean_energy_kj", "mean_fairness", "pg_loss", "v_loss",
            "entropy", "approx_kl", "clip_fraction", "explained_variance", "learning_rate"]


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def stat(out, name):
    path = os.path.join(out, "evals", name, "summary.json")
    with open(path) as f:
        m = json.load(f)["metrics"]["return"]
    return m["mean"], m["ci95"]


def curve(metric_rows, after_update, t0):
    """(m10 training s, eval return, its ci95, update) of every evaluation after `after_update`."""
    return [(float(r["train_s"]) - t0, float(r["eval_return"]), float(r["eval_return_ci95"]),
             int(r["update"]))
            for r in metric_rows
            if int(r["update"]) > after_update and r["eval_return"] != "NaN"]


def clears(points, bar):
    """The first point from which every evaluation's mean is above `bar`, or None."""
    for i, p in enumerate(points):
        if all(q[1] > bar for q in points[i:]):
            return p
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/results/scale")
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--m3-episodes", type=int, default=32000)
    ap.add_argument("--m10-episodes", type=int, default=9600)
    ap.add_argument("--rerun-policy", help="the rerun from scratch, exported")
    ap.add_argument("--published-policy", help="transfer.sh's entity-m10, exported")
    a = ap.parse_args()
    out, tag = a.out, f"m10-{a.seed}-{a.episodes}"

    ft = rows(os.path.join(out, "runs", "entity-m3-ft-m10", "metrics.csv"))
    scratch = rows(os.path.join(out, "runs", "entity-m10-s0-eval5", "metrics.csv"))
    published = rows(os.path.join(out, "runs", "entity-m10-s0", "metrics.csv"))
    # The m3 run's rows: up to the first that reached its episodes (the update's last round
    # may overshoot them).
    m3_end = next((i + 1 for i, r in enumerate(ft) if int(r["episodes"]) >= a.m3_episodes), len(ft))
    m3_rows = ft[:m3_end]
    if not m3_rows or len(m3_rows) == len(ft):
        sys.exit("finetune_table: runs/entity-m3-ft-m10 has no m3 rows or no m10 rows")
    m3_last = m3_rows[-1]
    m3_updates, m3_train_s = int(m3_last["update"]), float(m3_last["train_s"])

    # The m3 run made again repeats transfer.sh's (runs/entity-m3-s0), and the rerun from
    # scratch transfer.sh's m10 run: every learning column, bit for bit.
    m3_published = rows(os.path.join(out, "runs", "entity-m3-s0", "metrics.csv"))
    m3_differing = [(r["update"], c) for r, p in zip(m3_rows, m3_published) for c in LEARNING
                    if r[c] != p[c]]
    differing = [(r["update"], c) for r, p in zip(scratch, published) for c in LEARNING
                 if r[c] != p[c]]
    same_rows = min(len(scratch), len(published))
    same_weights = None
    if a.rerun_policy and a.published_policy:
        with open(os.path.join(a.rerun_policy, "policy.safetensors"), "rb") as f1, \
                open(os.path.join(a.published_policy, "policy.safetensors"), "rb") as f2:
            same_weights = f1.read() == f2.read()

    loiter, fair = stat(out, f"heuristic-loiter-{tag}"), stat(out, f"heuristic-fair-0.7-{tag}")
    bar = max(loiter[0] + loiter[1], fair[0] + fair[1])
    ft_curve = curve(ft, m3_updates, m3_train_s)
    sc_curve = curve(scratch, 0, 0.0)
    ft_clear, sc_clear = clears(ft_curve, bar), clears(sc_curve, bar)
    zero_shot = stat(out, f"entity-{tag}")
    final = {"fine-tuned": stat(out, f"entity-m3-ft-m10-{tag}"),
             "from scratch": stat(out, f"entity-m10-{tag}")}
    # When the run from scratch first matched the m3 policy carried over untrained.
    sc_zero = clears(sc_curve, zero_shot[0])
    ft_m10_s = float(ft[-1]["train_s"]) - m3_train_s
    sc_same_budget = [p for p in sc_curve if p[0] <= ft_m10_s]

    # Training seconds per update at m10 (from scratch) over those at m3.
    cost_ratio = (float(scratch[-1]["train_s"]) / len(scratch)) / (m3_train_s / m3_updates)
    record = {
        "heuristic_bar": bar,
        "update_cost_m10_over_m3": cost_ratio,
        "m3": {"updates": m3_updates, "train_s": m3_train_s, "episodes": int(m3_last["episodes"])},
        "fine_tune": {"updates": len(ft) - len(m3_rows), "m10_train_s": ft_m10_s,
                      "m10_episodes": int(ft[-1]["episodes"]) - int(m3_last["episodes"]),
                      "clears_heuristics_s": ft_clear and ft_clear[0],
                      "clears_heuristics_update": ft_clear and ft_clear[3],
                      "first_eval": ft_curve[0][:3],
                      "last_eval": ft_curve[-1][:3],
                      "return": final["fine-tuned"][0], "ci95": final["fine-tuned"][1]},
        "from_scratch": {"updates": len(scratch), "train_s": float(scratch[-1]["train_s"]),
                         "clears_heuristics_s": sc_clear and sc_clear[0],
                         "clears_heuristics_update": sc_clear and sc_clear[3],
                         "first_eval": sc_curve[0][:3],
                         "at_fine_tune_budget": sc_same_budget[-1][:3] if sc_same_budget else None,
                         "last_eval": sc_curve[-1][:3],
                         "matches_zero_shot_s": sc_zero and sc_zero[0],
                         "return": final["from scratch"][0], "ci95": final["from scratch"][1]},
        "zero_shot": {"return": zero_shot[0], "ci95": zero_shot[1]},
        "rerun": {"rows_compared": same_rows, "differing_learning_cells": len(differing),
                  "same_exported_weights": same_weights,
                  "m3_rows_compared": min(len(m3_rows), len(m3_published)),
                  "m3_differing_learning_cells": len(m3_differing)},
    }
    with open(os.path.join(out, "finetune.json"), "w") as f:
        json.dump(record, f, indent=1)
        f.write("\n")

    def t(s):
        return "—" if s is None else f"{s / 60:.1f} min"
    p = print
    p("# Fine-tuning the m3 policy at m10, against training there from scratch")
    p()
    p(f"Made by `./deploy/finetune.sh --m10-episodes {a.m10_episodes} --episodes {a.episodes} "
      f"--seed {a.seed}` (issue 41, part 6), with")
    p("`deploy/finetune_table.py`. The m3 policy (deploy/entity.toml at the paper's scenario, "
      f"training seed 0, {int(m3_last['episodes']):,} episodes, {m3_updates} updates, "
      f"{t(m3_train_s)} of training) resumed")
    p(f"at `deploy/scale/m10.toml` for {a.m10_episodes:,} more episodes "
      "(`learner --resume RUN --config deploy/entity.toml --config deploy/scale/m10.toml`;")
    p("fast.toml's learning rate decays on over the new total), against the same configuration")
    p("trained at m10 from scratch (training seed 0, 19,200 episodes). Both evaluated during")
    p("training every 5 updates on 64 held-out episodes.")
    p()
    p("## Time to the heuristics at m10")
    p()
    p(f"Training time at m10 (the runs' `train_s`, evaluation left out) until the evaluation "
      f"during training clears both heuristics' upper 95% bounds ({bar:.2f}: heuristic-loiter "
      f"{loiter[0]:.2f} ± {loiter[1]:.2f}, heuristic-fair:0.7 {fair[0]:.2f} ± {fair[1]:.2f} on "
      f"{a.episodes} episodes of seed {a.seed}) and stays above it.")
    p()
    p("| run | m10 updates | m10 training | clears both heuristics | first evaluation | last evaluation |")
    p("|---|---|---|---|---|---|")
    fe, le = ft_curve[0], ft_curve[-1]
    p(f"| m3 policy fine-tuned at m10 | {len(ft) - len(m3_rows)} | {t(ft_m10_s)} | "
      f"{t(ft_clear and ft_clear[0])} (update {ft_clear[3] - m3_updates if ft_clear else '—'}) | "
      f"{fe[1]:.2f} ± {fe[2]:.2f} | {le[1]:.2f} ± {le[2]:.2f} |")
    fe, le = sc_curve[0], sc_curve[-1]
    p(f"| from scratch at m10 | {len(scratch)} | {t(float(scratch[-1]['train_s']))} | "
      f"{t(sc_clear and sc_clear[0])} (update {sc_clear[3] if sc_clear else '—'}) | "
      f"{fe[1]:.2f} ± {fe[2]:.2f} | {le[1]:.2f} ± {le[2]:.2f} |")
    p()
    if sc_same_budget:
        s = sc_same_budget[-1]
        p(f"After the fine-tune's {t(ft_m10_s)} at m10 the run from scratch evaluated "
          f"{s[1]:.2f} ± {s[2]:.2f} (update {s[3]}). ", end="")
    p(f"The m3 policy needed {t(m3_train_s)} of training at m3 first, where an update took "
      f"1/{cost_ratio:.1f} of one at m10 (training seconds per update of the two runs). "
      f"The run from scratch "
      + ("never matched the m3 policy carried over untrained "
         f"({zero_shot[0]:.2f} ± {zero_shot[1]:.2f} on the 500 episodes)."
         if sc_zero is None else
         f"matched the m3 policy carried over untrained ({zero_shot[0]:.2f}) after "
         f"{t(sc_zero[0])}."))
    p()
    p(f"## Returns at m10 ({a.episodes} episodes of seed {a.seed}, the same as transfer.md's)")
    p()
    p("| policy | return |")
    p("|---|---|")
    p(f"| m3 policy, untrained at m10 (transfer.md) | {zero_shot[0]:.2f} ± {zero_shot[1]:.2f} |")
    p(f"| m3 policy fine-tuned at m10 | {final['fine-tuned'][0]:.2f} ± {final['fine-tuned'][1]:.2f} |")
    p(f"| from scratch at m10 (entity-m10) | {final['from scratch'][0]:.2f} ± "
      f"{final['from scratch'][1]:.2f} |")
    p(f"| heuristic-loiter | {loiter[0]:.2f} ± {loiter[1]:.2f} |")
    p(f"| heuristic-fair:0.7 | {fair[0]:.2f} ± {fair[1]:.2f} |")
    p()
    p("## Both trainings, again")
    p()
    verdict = "identical" if not differing else f"different in {len(differing)} cells"
    m3_verdict = "identical" if not m3_differing else f"different in {len(m3_differing)} cells"
    p(f"Both trainings were made before by transfer.sh, before the learner allocated with "
      f"mimalloc, and evaluated less often (which changes no learning column). The m3 run "
      f"made again agrees with runs/entity-m3-s0 on every learning column of its "
      f"{min(len(m3_rows), len(m3_published))} updates: {m3_verdict}. The rerun from scratch "
      f"(runs/entity-m10-s0-eval5) and runs/entity-m10-s0, over their {same_rows} updates: "
      f"{verdict}"
      + ("" if same_weights is None else
         ("; the exported weights are the same bytes as docs/results/policies/entity-m10."
          if same_weights else "; the exported weights differ from docs/results/policies/entity-m10."))
      + (" Its 500-episode evaluation is therefore transfer.sh's."
         if not differing and same_weights else ""))


if __name__ == "__main__":
    main()
