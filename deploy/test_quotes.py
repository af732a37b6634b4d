#!/usr/bin/env python3
"""Tests of deploy/quotes.py on hand-made evaluations (standard library only; test.sh runs it)."""

import json
import sys
import tempfile
import unittest
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import quotes  # noqa: E402


def evaluation(directory, returns, seed=7):
    directory.mkdir(parents=True)
    rows = "".join(f"{i},{r}\n" for i, r in enumerate(returns))
    (directory / "episodes.csv").write_text("episode,return\n" + rows)
    mean, ci = quotes.mean_ci(returns)
    summary = {"seed": seed, "episodes": len(returns),
               "metrics": {"return": {"mean": mean, "ci95": ci}}}
    (directory / "summary.json").write_text(json.dumps(summary))


class Quotes(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.TemporaryDirectory()
        self.base = Path(self.dir.name)
        # Returns 1, 2, 3 and 2, 2, 5: means 2 and 3 (95% half-widths 1.96 / √3 = 1.13 and
        # 1.96 · √3 / √3 = 1.96); a − b per episode: −1, 0, −2.
        evaluation(self.base / "a", [1.0, 2.0, 3.0])
        evaluation(self.base / "b", [2.0, 2.0, 5.0], seed=0)

    def tearDown(self):
        self.dir.cleanup()

    def check(self, text):
        page = self.base / "page.md"
        page.write_text(text)
        return quotes.run([page], write=False)

    def test_a_right_figure_passes_at_its_printed_precision(self):
        # a: s = 1, 1.96 / √3 = 1.1316; seed 7; b − a pooled over 6 episodes: mean 2.5.
        problems, markers = self.check(
            "x 2.00 ± 1.13<!--q eval:a:return --> at seed 7<!--q eval:a:seed -->, "
            "pooled 2.5<!--q pooled:a+b:return -->, 150%<!--q eval:b:return / eval:a:return -->\n"
        )
        self.assertEqual((problems, markers), ([], 4))

    def test_a_wrong_figure_fails_naming_both(self):
        problems, _ = self.check("x 2.00 ± 1.14<!--q eval:a:return -->\n")
        self.assertEqual(len(problems), 1)
        self.assertIn("quotes 2.00 ± 1.14", problems[0])
        self.assertIn("gives 2.00 ± 1.13", problems[0])
        self.assertIn("page.md:1", problems[0])

    def test_paired_differences_and_wins(self):
        # a − b per episode: −1, 0, −2: mean −1, s = 1, wins 0; signed figures keep the sign.
        problems, _ = self.check(
            "−1.00 ± 1.13<!--q paired:a:b:return --> (0<!--q wins:a:b:return --> wins), "
            "+1.0<!--q paired:b:a:return -->\n"
        )
        self.assertEqual(problems, [])

    def test_averaged_per_episode(self):
        # (a + b) / 2 per episode: 1.5, 2, 4: mean 2.5, s = 1.32, 1.96 · s / √3 = 1.50.
        problems, _ = self.check("2.50 ± 1.50<!--q averaged:a+b:return -->\n")
        self.assertEqual(problems, [])

    def test_an_interval_without_a_source_and_a_missing_source_fail(self):
        problems, _ = self.check("x 2.00 ± 1.13 and 3<!--q eval:nowhere:return -->\n")
        self.assertEqual(len(problems), 2)
        self.assertIn("has no source", " ".join(problems))
        self.assertIn("nowhere/summary.json", " ".join(problems))

    def test_code_blocks_are_not_read(self):
        problems, _ = self.check("```\n1.0 ± 0.2\n```\n")
        self.assertEqual(problems, [])

    def test_write_rewrites_from_the_source_keeping_the_precision(self):
        page = self.base / "page.md"
        page.write_text("x **9.9 ± 9.9<!--q eval:b:return -->** and +0.000<!--q paired:b:a:return -->\n")
        problems, _ = quotes.run([page], write=True)
        self.assertEqual(len(problems), 2)  # both were wrong before the rewrite
        self.assertEqual(
            page.read_text(),
            "x **3.0 ± 2.0<!--q eval:b:return -->** and +1.000<!--q paired:b:a:return -->\n",
        )
        self.assertEqual(quotes.run([page], write=False)[0], [])


if __name__ == "__main__":
    unittest.main()
