"""Checks a run directory and an export with the Python tools RL users bring (issue 16):

* TensorBoard's own reader (EventAccumulator) reads RUN/tb and finds every metrics.csv column
  as a scalar, at the env steps of metrics.csv, with its values, each step once;
* python/README.md's PyTorch snippet (its Python block that loads a safetensors file), run as
  printed, loads the newest checkpoint's model.safetensors
  and the exported policy.safetensors and reproduces the actor's assignment logits of the
  export's check vector to 1e-5.

Usage: check_run.py RUN_DIR EXPORT_DIR python/README.md
"""

import csv
import json
import math
import os
import re
import sys

import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

run_dir, export_dir, readme = sys.argv[1:4]
failures = []


def check(ok, message):
    if not ok:
        failures.append(message)


# --- TensorBoard --------------------------------------------------------------------------
with open(os.path.join(run_dir, "metrics.csv")) as f:
    rows = list(csv.DictReader(f))
acc = EventAccumulator(os.path.join(run_dir, "tb"), size_guidance={"scalars": 0})
acc.Reload()
tags = set(acc.Tags()["scalars"])
# The eval_* columns are NaN where an update was not evaluated and TensorBoard gets no point
# there, so a run that never evaluated has no eval/ tags.
columns = [c for c in rows[0].keys()
           if not (c.startswith("eval_") and all(r[c] == "NaN" for r in rows))]
check(len([t for t in tags if not t.startswith("episode/")]) == len(columns),
      f"{len(tags)} scalar tags for {len(columns)} columns: {sorted(tags)}")
steps = [int(r["env_steps"]) for r in rows]
for column, tag in [("mean_return", "train/return"), ("pg_loss", "losses/policy"),
                    ("v_loss", "losses/value"), ("approx_kl", "charts/approx_kl"),
                    ("mean_final_fairness", "train/final_fairness"),
                    ("samples_per_s", "perf/samples_per_s"), ("update", "charts/update")]:
    events = acc.Scalars(tag) if tag in tags else []
    check([e.step for e in events] == steps,
          f"{tag}: steps {[e.step for e in events]}, metrics.csv env_steps {steps}")
    for e, r in zip(events, rows):
        want = float(r[column])
        check(math.isclose(e.value, want, rel_tol=1e-6, abs_tol=1e-6),
              f"{tag} at step {e.step}: {e.value}, metrics.csv {column} = {want}")
with open(os.path.join(run_dir, "episodes.csv")) as f:
    episodes = list(csv.DictReader(f))
ep_events = acc.Scalars("episode/return") if "episode/return" in tags else []
check([e.step for e in ep_events] == [int(r["episode"]) for r in episodes],
      "episode/return: one event per episodes.csv row, at its episode number")
check("config" in acc.Tags().get("tensors", []), "the resolved config as text (tag 'config')")

# --- PyTorch ------------------------------------------------------------------------------
text = open(readme).read()
snippets = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "load_file(" in b]
if len(snippets) != 1:
    sys.exit(f"check_run: {readme} has {len(snippets)} Python blocks that load a safetensors file, not 1")
snippet = snippets[0]
with open(os.path.join(export_dir, "policy.json")) as f:
    policy = json.load(f)
expected = torch.tensor(policy["check"]["logits"])
ckpts = sorted(d for d in os.listdir(os.path.join(run_dir, "checkpoints")) if d.startswith("update-"))
newest = os.path.join(run_dir, "checkpoints", ckpts[-1], "model.safetensors")
check(os.path.samefile(policy["checkpoint"], os.path.dirname(newest)),
      f"the export is of {policy['checkpoint']}, the newest checkpoint is {newest}")
for path in [newest, os.path.join(export_dir, "policy.safetensors")]:
    code = re.sub(r'^path = .*$', f"path = {path!r}", snippet, count=1, flags=re.M)
    scope = {"obs": torch.tensor(policy["check"]["observation"])}
    exec(code, scope)
    logits = scope["logits"]
    check(tuple(logits.shape) == (policy["env"]["num_uavs"], policy["env"]["num_subcarriers"],
                                  policy["env"]["num_users"] + 1),
          f"{path}: logits shape {tuple(logits.shape)}")
    if logits.numel() == expected.numel():
        diff = (logits.reshape(-1) - expected).abs().max().item()
        check(diff <= 1e-5, f"{path}: logits differ from the Rust actor's by {diff}")
        print(f"check_run: {path}: logits match the Rust actor's (max |diff| {diff:.2e})")

print(f"check_run: TensorBoard: {len(tags)} scalar tags, {len(steps)} updates, "
      f"{len(ep_events)} episodes read back")
if failures:
    print("check_run: FAILED:\n  " + "\n  ".join(failures), file=sys.stderr)
    sys.exit(1)
print("check_run: ok")
