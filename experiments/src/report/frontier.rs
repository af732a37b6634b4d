//! The return–fairness frontier (issue 31): every evaluation is a point at its mean final
//! fairness (x) and mean return (y), each with its 95% interval. Heuristic-fair's margins and
//! heuristic-loiter (a margin of ∞) make one line, each learned policy's evaluations at
//! several hold-back margins another; and for every heuristic point, whether a learned point
//! dominates it: fairness at least as high and a return whose interval lies wholly above.

use std::fmt::Write as _;
use std::path::Path;

use plotters::coord::Shift;
use plotters::element::ErrorBar;
use plotters::prelude::*;

use super::{bounds, chart_2d, draw_legend, draw_mesh, err, read_summary, DrawResult, FONT_NAME};

/// The learned lines' colours (Tableau's ten without its grey, black being the heuristics'):
/// a frontier has a line per trained policy, more than the T sweep's six colours.
const LINE_COLORS: [RGBColor; 9] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
use crate::ExperimentError;

/// A mean and the half-width of its 95% interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// The mean over the episodes.
    pub mean: f64,
    /// 1.96 standard errors.
    pub ci95: f64,
}

impl Interval {
    /// The interval's lower end.
    pub fn low(self) -> f64 {
        self.mean - self.ci95
    }

    /// The interval's upper end.
    pub fn high(self) -> f64 {
        self.mean + self.ci95
    }
}

/// One evaluation on the frontier.
#[derive(Debug, Clone, PartialEq)]
pub struct FrontierPoint {
    /// summary.json's `policy` (a path, or `heuristic-fair:0.1`, with the hold-back if set).
    pub label: String,
    /// The line it belongs to: `heuristics`, or the learned policy's path.
    pub series: String,
    /// Whether it is a hand-written policy (a heuristic) rather than a learned one.
    pub heuristic: bool,
    /// The `fairness_exponent` β the policy was trained with (1 for the heuristics).
    pub trained_beta: f64,
    /// The hold-back margin in effect during the evaluation (heuristic-fair's margin).
    pub hold_back: Option<f64>,
    /// Evaluation episodes.
    pub episodes: usize,
    /// The return under eq. 32 (every evaluation scores β = 1).
    pub ret: Interval,
    /// The final fairness f̂(T) of each episode.
    pub fairness: Interval,
    /// The episode's energy (kJ).
    pub energy_kj: Interval,
}

impl FrontierPoint {
    /// From an evaluation directory's summary.json.
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let (path, v) = read_summary(dir)?;
        let malformed = |message: String| ExperimentError::Malformed {
            path: path.clone(),
            message,
        };
        let interval = |name: &str| -> Result<Interval, ExperimentError> {
            let stat = &v["metrics"][name];
            match (stat["mean"].as_f64(), stat["ci95"].as_f64()) {
                (Some(mean), Some(ci95)) => Ok(Interval { mean, ci95 }),
                _ => Err(malformed(format!(
                    "needs `metrics.{name}.mean` and `.ci95` (written by eval)"
                ))),
            }
        };
        let (Some(label), Some(method), Some(episodes)) = (
            v["policy"].as_str(),
            v["method"].as_str(),
            v["episodes"].as_u64(),
        ) else {
            return Err(malformed(
                "needs `policy`, `method` and `episodes` (written by eval)".into(),
            ));
        };
        let heuristic = method.starts_with("heuristic");
        let series = if heuristic {
            "heuristics".to_string()
        } else {
            label
                .split(" with hold_back_margin")
                .next()
                .unwrap_or(label)
                .to_string()
        };
        Ok(Self {
            label: label.to_string(),
            series,
            heuristic,
            trained_beta: v["trained_fairness_exponent"].as_f64().unwrap_or(1.0),
            hold_back: v["hold_back_margin"].as_f64(),
            episodes: episodes as usize,
            ret: interval("return")?,
            fairness: interval("final_fairness")?,
            energy_kj: interval("energy_kj")?,
        })
    }

    /// A short name for tables and the legend: the heuristic, or the learned policy's
    /// directory with its training β.
    pub fn name(&self) -> String {
        if self.heuristic {
            return self.label.clone();
        }
        // A checkpoint is named by its run: runs/x/checkpoints/update-000938 → x.
        let path = Path::new(&self.series);
        let run = match path.parent() {
            Some(parent) if parent.file_name().is_some_and(|n| n == "checkpoints") => {
                parent.parent().unwrap_or(path)
            }
            _ => path,
        };
        let dir = run
            .file_name()
            .map_or(self.series.clone(), |n| n.to_string_lossy().into_owned());
        format!("{dir} (trained β = {})", self.trained_beta)
    }
}

/// Whether a learned point dominates heuristic point `h`, and the best learned point that has
/// at least `h`'s fairness.
#[derive(Debug, Clone, PartialEq)]
pub struct Domination<'a> {
    /// The heuristic point.
    pub heuristic: &'a FrontierPoint,
    /// The learned point with fairness ≥ the heuristic's whose return interval starts
    /// highest; `None` if no learned point is that fair.
    pub best: Option<&'a FrontierPoint>,
}

impl Domination<'_> {
    /// The best point's lower return bound minus the heuristic's upper one: > 0 when the
    /// intervals do not overlap (dominated); `None` without a best point.
    pub fn margin(&self) -> Option<f64> {
        self.best.map(|b| b.ret.low() - self.heuristic.ret.high())
    }

    /// Fairness at least as high and a return interval wholly above the heuristic's.
    pub fn dominated(&self) -> bool {
        self.margin().is_some_and(|m| m > 0.0)
    }
}

/// For every heuristic point (in order of fairness), the learned point that comes closest to
/// dominating it.
pub fn dominance(points: &[FrontierPoint]) -> Vec<Domination<'_>> {
    let mut heuristics: Vec<&FrontierPoint> = points.iter().filter(|p| p.heuristic).collect();
    heuristics.sort_by(|a, b| a.fairness.mean.total_cmp(&b.fairness.mean));
    heuristics
        .into_iter()
        .map(|h| Domination {
            heuristic: h,
            best: points
                .iter()
                .filter(|p| !p.heuristic && p.fairness.mean >= h.fairness.mean)
                .max_by(|a, b| a.ret.low().total_cmp(&b.ret.low())),
        })
        .collect()
}

/// The lines of the figure: points grouped by series (heuristics first), each sorted by
/// fairness.
fn series(points: &[FrontierPoint]) -> Vec<(String, Vec<&FrontierPoint>)> {
    let mut names: Vec<&str> = points.iter().map(|p| p.series.as_str()).collect();
    names.sort_by_key(|n| (*n != "heuristics", *n));
    names.dedup();
    names
        .into_iter()
        .map(|name| {
            let mut of: Vec<&FrontierPoint> = points.iter().filter(|p| p.series == name).collect();
            of.sort_by(|a, b| a.fairness.mean.total_cmp(&b.fairness.mean));
            (of[0].name_of_series(), of)
        })
        .collect()
}

impl FrontierPoint {
    fn name_of_series(&self) -> String {
        if self.heuristic {
            "heuristic-fair at its margins, heuristic-loiter".to_string()
        } else {
            self.name()
        }
    }

    /// The annotation beside the point: its margin.
    fn tag(&self) -> String {
        match (self.heuristic, self.hold_back) {
            (true, Some(m)) => format!("{m}"),
            (true, None) => self.label.trim_start_matches("heuristic-").to_string(),
            (false, Some(m)) => format!("hb {m}"),
            (false, None) => String::new(),
        }
    }
}

/// Return (y) against final fairness (x), both with their 95% intervals.
pub(super) fn figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[FrontierPoint],
) -> DrawResult {
    let (x_lo, x_hi) = bounds(
        points
            .iter()
            .flat_map(|p| [p.fairness.low(), p.fairness.high()]),
    );
    let (y_lo, y_hi) = bounds(points.iter().flat_map(|p| [p.ret.low(), p.ret.high()]));
    let mut chart = chart_2d(
        root,
        "Return against fairness: learned policies and the heuristics",
        x_lo..x_hi.min(1.0).max(x_lo + 1e-6),
        y_lo..y_hi,
    )?;
    draw_mesh(
        &mut chart,
        "final fairness f̂(T) (mean ± 95% CI over the evaluation episodes)",
        "return under eq. 32 (mean ± 95% CI)",
    )?;
    let mut learned = 0;
    for (name, of) in series(points) {
        let color = if of[0].heuristic {
            BLACK
        } else {
            learned += 1;
            LINE_COLORS[(learned - 1) % LINE_COLORS.len()]
        };
        let xy: Vec<(f64, f64)> = of.iter().map(|p| (p.fairness.mean, p.ret.mean)).collect();
        chart
            .draw_series(LineSeries::new(xy.clone(), color.mix(0.7).stroke_width(2)))
            .map_err(err)?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
            });
        chart
            .draw_series(of.iter().map(|p| {
                ErrorBar::new_vertical(
                    p.fairness.mean,
                    p.ret.low(),
                    p.ret.mean,
                    p.ret.high(),
                    color.stroke_width(1),
                    6,
                )
            }))
            .map_err(err)?;
        chart
            .draw_series(of.iter().map(|p| {
                ErrorBar::new_horizontal(
                    p.ret.mean,
                    p.fairness.low(),
                    p.fairness.mean,
                    p.fairness.high(),
                    color.stroke_width(1),
                    6,
                )
            }))
            .map_err(err)?;
        chart
            .draw_series(xy.iter().map(|&c| Circle::new(c, 4, color.filled())))
            .map_err(err)?;
        chart
            .draw_series(of.iter().map(|p| {
                Text::new(
                    p.tag(),
                    (p.fairness.mean, p.ret.mean),
                    (FONT_NAME, 14).into_font().color(&color),
                )
            }))
            .map_err(err)?;
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 15)
}

/// The frontier's section of report.md: every point, then the dominance of each heuristic
/// point.
pub(super) fn markdown(md: &mut String, points: &[FrontierPoint]) {
    md.push_str(
        "## Return–fairness frontier\n\n\
         Every evaluation scores the return under eq. 32 (β = 1) with R̄_k reset each \
         episode, whatever the policy was trained with; ± is the 95% interval of the mean.\n\n\
         | policy | trained β | hold-back (evaluation) | episodes | return | final fairness | energy (kJ) |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for (_, of) in series(points) {
        for p in of {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.2} ± {:.2} | {:.3} ± {:.3} | {:.2} ± {:.2} |",
                p.name(),
                p.trained_beta,
                p.hold_back.map_or("—".to_string(), |m| m.to_string()),
                p.episodes,
                p.ret.mean,
                p.ret.ci95,
                p.fairness.mean,
                p.fairness.ci95,
                p.energy_kj.mean,
                p.energy_kj.ci95,
            );
        }
    }
    let dominance = dominance(points);
    if dominance.is_empty() {
        return;
    }
    md.push_str(
        "\nEach heuristic point against the learned point with at least its fairness whose \
         return interval starts highest: dominated when that interval lies wholly above the \
         heuristic's (margin = learned lower bound − heuristic upper bound > 0).\n\n\
         | heuristic | its fairness | its return | best learned point as fair | its fairness | its return | margin | dominated |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for d in &dominance {
        let h = d.heuristic;
        let (best, fairness, ret) = match d.best {
            Some(b) => (
                format!(
                    "{}{}",
                    b.name(),
                    b.hold_back
                        .map_or(String::new(), |m| format!(", hold-back {m}"))
                ),
                format!("{:.3}", b.fairness.mean),
                format!("{:.2} ± {:.2}", b.ret.mean, b.ret.ci95),
            ),
            None => ("none that fair".into(), "—".into(), "—".into()),
        };
        let _ = writeln!(
            md,
            "| {} | {:.3} | {:.2} ± {:.2} | {best} | {fairness} | {ret} | {} | {} |",
            h.label,
            h.fairness.mean,
            h.ret.mean,
            h.ret.ci95,
            d.margin().map_or("—".to_string(), |m| format!("{m:+.2}")),
            if d.dominated() { "yes" } else { "**no**" },
        );
    }
    let undominated = dominance.iter().filter(|d| !d.dominated()).count();
    let _ = writeln!(
        md,
        "\n{} of {} heuristic points dominated.\n",
        dominance.len() - undominated,
        dominance.len()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(series: &str, heuristic: bool, fairness: f64, ret: f64, ci: f64) -> FrontierPoint {
        FrontierPoint {
            label: series.to_string(),
            series: series.to_string(),
            heuristic,
            trained_beta: 1.0,
            hold_back: None,
            episodes: 500,
            ret: Interval {
                mean: ret,
                ci95: ci,
            },
            fairness: Interval {
                mean: fairness,
                ci95: 0.002,
            },
            energy_kj: Interval {
                mean: 5.0,
                ci95: 0.1,
            },
        }
    }

    /// By hand: a heuristic at (0.96, 12 ± 0.5) is dominated by a learned point at least as
    /// fair whose return interval starts above 12.5, not by a fairer one that overlaps, nor by
    /// a better-paid one that is less fair.
    #[test]
    fn a_heuristic_point_is_dominated_only_by_a_fairer_point_with_a_wholly_higher_return() {
        let points = vec![
            point("heuristics", true, 0.96, 12.0, 0.5),
            point("heuristics", true, 0.80, 19.0, 0.5),
            point("a", false, 0.70, 21.0, 0.5), // better paid, less fair than both
            point("b", false, 0.97, 12.9, 0.3), // fairer, 12.6 > 12.5: dominates 0.96
            point("c", false, 0.98, 12.4, 0.3), // fairer, overlapping
        ];
        let d = dominance(&points);
        assert_eq!(d.len(), 2);
        // In order of fairness: 0.80 first. Only b and c are as fair; b's 12.6 < 19.5.
        assert_eq!(d[0].heuristic.fairness.mean, 0.80);
        assert_eq!(d[0].best.unwrap().series, "b");
        assert!(!d[0].dominated());
        assert!((d[0].margin().unwrap() - (12.6 - 19.5)).abs() < 1e-12);
        assert_eq!(d[1].best.unwrap().series, "b");
        assert!(d[1].dominated());
        assert!((d[1].margin().unwrap() - 0.1).abs() < 1e-12);
        // Nothing as fair as 0.99.
        let lonely = vec![
            point("heuristics", true, 0.99, 11.0, 0.4),
            point("a", false, 0.7, 21.0, 0.5),
        ];
        let d = dominance(&lonely);
        assert!(d[0].best.is_none() && d[0].margin().is_none() && !d[0].dominated());
    }
}
