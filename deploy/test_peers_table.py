"""deploy/peers_table.py on a hand-made work directory: the settle times, the choice of each
TorchRL trainer's best configuration (on its evaluation during training, not on the final
episodes), the factor and the wins the page states. `python3 -m unittest deploy/test_peers_table.py`
(deploy/test.sh runs it)."""

import csv
import json
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent / "peers_table.py"


def write_eval(d: Path, ret: float, fairness: float, energy: float, n: int = 10, seed: int = 7):
    d.mkdir(parents=True)
    metrics = {key: {"mean": v, "std": 1.0, "ci95": 0.5, "min": v, "max": v}
               for key, v in (("return", ret), ("final_fairness", fairness), ("energy_kj", energy))}
    (d / "summary.json").write_text(json.dumps({"episodes": n, "seed": seed, "metrics": metrics}))


def write_csv(path: Path, header: list, rows: list):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def write_torchrl(work: Path, name: str, points: list, final_return: float, energy: float):
    header = ["iteration", "wall_s", "train_s", "frames", "episodes", "mean_return", "eval_return",
              "eval_s", "env_steps_per_s", "update_samples_per_s"]
    rows = [[i + 1, t + 1, t, 6000 * (i + 1), 100, 1.0, r, 1.0, 150.0, 40000.0]
            for i, (t, r) in enumerate(points)]
    write_csv(work / name / "log.csv", header, rows)
    metrics = {key: {"mean": v, "std": 2.0, "min": v, "max": v}
               for key, v in (("return", final_return), ("final_fairness", 0.8), ("energy_kj", energy))}
    (work / name / "policy.pt").write_bytes(b"weights")
    (work / name / "eval-7-10.json").write_text(json.dumps(
        {"episodes": 10, "seed": 7, "metrics": metrics, "repairs": {"power_scaled": 3}}))


class PeersTable(unittest.TestCase):
    def test_settle_times_best_configurations_and_wins(self):
        with tempfile.TemporaryDirectory() as tmp:
            work, out = Path(tmp) / "work", Path(tmp) / "out"
            write_eval(work / "evals/heuristic-loiter-7-10", 18.0, 0.7, 8.0)
            write_eval(work / "evals/heuristic-fair-0.7-7-10", 19.0, 0.8, 8.0)
            write_eval(work / "evals/fast-s0-7-10", 21.0, 0.9, 6.0)
            # swarmrl: above 19 (both heuristics) first at 120 s of training.
            header = ["update", "env_steps", "episodes", "samples_per_s", "gather_s", "update_s",
                      "train_s", "eval_return"]
            (work / "fast-s0").mkdir(parents=True)
            (work / "fast-s0/config.toml").write_text(
                "[env]\nnum_uavs = 3\n\n[mahppo]\nminibatch_size = 500\nreuse = 4\n")
            write_csv(work / "fast-s0/metrics.csv", header, [
                [1, 1000, 10, 5000, 1.0, 0.5, 60, 17.0],
                [2, 2000, 20, 7000, 1.0, 0.5, 90, "NaN"],
                [3, 3000, 30, 6000, 1.0, 0.5, 120, 19.5],
                [4, 4000, 40, 6000, 1.0, 0.5, 150, 18.9],
            ])
            # mappo 3e-4 ends lower during training but higher on the final episodes; 1e-3 is
            # chosen (the final episodes must not choose). 1e-3 clears 19 at 300 s: 2.5x later.
            write_torchrl(work, "torchrl-mappo-3e-4", [(60, 15.0), (200, 18.0), (400, 18.5)],
                          20.5, 7.0)
            write_torchrl(work, "torchrl-mappo-1e-3", [(60, 16.0), (300, 19.2), (500, 19.6)],
                          20.0, 5.0)
            # ippo never clears both heuristics.
            write_torchrl(work, "torchrl-ippo-3e-4", [(60, 14.0), (500, 18.9)], 18.0, 7.0)
            (work / "machine.txt").write_text("AMD EPYC, family 26 model 2, 2 cores, 24 GiB\n")
            subprocess.run([sys.executable, str(SCRIPT), "--work", str(work), "--out", str(out),
                            "--episodes", "10", "--seed", "7", "--minutes", "10",
                            "--grid", "mappo:3e-4 mappo:1e-3 ippo:3e-4"], check=True)
            md = (out / "peers.md").read_text()
            data = json.loads((out / "peers.json").read_text())
            # The page is made again from the copied data alone (results.sh --check does this),
            # and a changed figure in that data fails the check.
            self.assertTrue((out / "peers/torchrl-mappo-1e-3/policy.pt").exists())
            check = [sys.executable, str(SCRIPT), "--out", str(out), "--check"]
            subprocess.run(check, check=True, capture_output=True)
            log = out / "peers/torchrl-ippo-3e-4/log.csv"
            log.write_text(log.read_text().replace("18.9", "19.1"))
            failed = subprocess.run(check, capture_output=True, text=True)
            self.assertNotEqual(failed.returncode, 0)
            self.assertIn("peers.md", failed.stderr)

        t = data["trainers"]
        self.assertEqual(t["swarmrl fast.toml"]["settle_s"], 120.0)
        self.assertEqual(t["torchrl-mappo lr 1e-3"]["settle_s"], 300.0)
        self.assertIsNone(t["torchrl-mappo lr 3e-4"]["settle_s"])
        self.assertIsNone(t["torchrl-ippo lr 3e-4"]["settle_s"])
        self.assertTrue(t["torchrl-mappo lr 1e-3"]["chosen"])
        self.assertFalse(t["torchrl-mappo lr 3e-4"]["chosen"])
        self.assertTrue(t["torchrl-ippo lr 3e-4"]["chosen"])
        self.assertIn("| **torchrl-mappo lr 1e-3** |", md)
        self.assertIn("| torchrl-mappo lr 3e-4 |", md)
        self.assertIn("cleared both heuristics after 5.0 min, swarmrl after 2.0 min: 2.5× later", md)
        self.assertIn("torchrl-ippo lr 3e-4 did not clear both heuristics in its 8.3 min of "
                      "training; swarmrl did after 2.0 min (a factor of more than 4.2)", md)
        # Energy 5.0 kJ against swarmrl's 6.0: TorchRL's win is stated; its return is not one.
        self.assertIn("TorchRL wins on energy_kj: 5.000 against swarmrl's 6.000", md)
        self.assertNotIn("wins on return", md)
        # Throughput: swarmrl's update trains 4 × 1000 transitions × 3 UAVs in 0.5 s, 24000
        # agent-steps/s (not metrics.csv's samples_per_s, the slots gathered per second):
        # TorchRL's 40000 is a win the page states; its 150 env steps/s against 1000 is not.
        self.assertEqual(t["swarmrl fast.toml"]["curve"]["update_samples_per_s"], 24000.0)
        self.assertIn("TorchRL wins on update samples/s: 40000 against swarmrl's 24000.", md)
        self.assertNotIn("wins on env steps/s", md)
        # The TorchRL interval is computed from its std: 1.96 · 2 / √10.
        self.assertIn("20.00 ± 1.24", md)
        self.assertIn("AMD EPYC, family 26 model 2", md)
        # swarmrl's env steps/s: 4000 steps over 4 s of gathering; its update samples/s above.
        self.assertIn("| 1000 | 24000 |", md)


if __name__ == "__main__":
    unittest.main()
