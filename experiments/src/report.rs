//! The report of a set of training runs and evaluations: figures (PNG and SVG, with the
//! `plotters` crate) and a markdown `report.md` with the tables, as in the paper's Sec. IV.
//!
//! Figures: training curves (mean episode return vs episode, each run smoothed over the five
//! nearest values as in Fig. 3, the band spanning the seeds of a method), histograms of the
//! evaluation return (Fig. 4) and energy (Fig. 9), CDFs of the final fairness (Fig. 8) and of
//! the energy efficiency for several T (Fig. 7), and one evaluation episode's trajectories in
//! 3D and from above (Fig. 5–6).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::coord::cartesian::Cartesian2d;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::method::{Kind, Method};
use crate::ExperimentError;

pub mod frontier;
use frontier::FrontierPoint;

/// DejaVu Sans (Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`), embedded so figures
/// render the same on every machine, with or without system fonts.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FONT_NAME: &str = "sans-serif";

/// A CSV file as named columns of numbers (non-numeric cells are NaN).
#[derive(Debug, Clone, Default)]
pub struct Table {
    /// Column names.
    pub names: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<f64>>,
    /// Raw cells of text columns (e.g. `kind`), by column.
    pub text: BTreeMap<String, Vec<String>>,
}

impl Table {
    /// Reads `path` (the `csv` crate's reader; rows may be shorter or longer than the header).
    pub fn read(path: &Path) -> Result<Self, ExperimentError> {
        let text = std::fs::read_to_string(path).map_err(ExperimentError::io(path))?;
        let not_csv = |e: csv::Error| ExperimentError::Malformed {
            path: path.to_path_buf(),
            message: format!("is not CSV: {e}"),
        };
        let mut reader = csv::ReaderBuilder::new()
            .flexible(true)
            .from_reader(text.as_bytes());
        let names: Vec<String> = reader
            .headers()
            .map_err(not_csv)?
            .iter()
            .map(str::to_string)
            .collect();
        let mut table = Table {
            names,
            ..Table::default()
        };
        for record in reader.records() {
            let record = record.map_err(not_csv)?;
            let mut row = Vec::with_capacity(record.len());
            for (i, c) in record.iter().enumerate() {
                match c.parse::<f64>() {
                    Ok(v) => row.push(v),
                    Err(_) => {
                        row.push(f64::NAN);
                        if !c.is_empty() {
                            let name = table.names.get(i).cloned().unwrap_or_default();
                            let col = table.text.entry(name).or_default();
                            col.resize(table.rows.len(), String::new());
                            col.push(c.to_string());
                        }
                    }
                }
            }
            table.rows.push(row);
        }
        Ok(table)
    }

    /// The column `name`.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.get(i).copied().unwrap_or(f64::NAN))
                .collect(),
        )
    }
}

/// A training run directory.
#[derive(Debug, Clone)]
pub struct TrainingRun {
    /// The directory read.
    pub dir: PathBuf,
    /// The algorithm trained.
    pub method: Method,
    /// The training seed (`[mahppo] seed`).
    pub seed: u64,
    /// Return of every training episode, in order.
    pub returns: Vec<f64>,
    /// Wall time of the training (s), from the last metrics row.
    pub wall_s: f64,
    /// The configuration's name in figures: the directory's name without a trailing
    /// `-s<N>` or `-seed<N>` (so the seeds of one configuration share a colour).
    pub label: String,
    /// The evaluations during training (`run.eval_every_updates`): (training seconds, mean
    /// evaluation return), in order; empty if the run had none.
    pub eval_curve: Vec<(f64, f64)>,
}

/// `fast-s1` → `fast`, `toward-seed0` → `toward`, `paper` → `paper`.
pub fn configuration_label(dir_name: &str) -> String {
    for marker in ["-seed", "-s"] {
        if let Some(i) = dir_name.rfind(marker) {
            let digits = &dir_name[i + marker.len()..];
            if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
                return dir_name[..i].to_string();
            }
        }
    }
    dir_name.to_string()
}

impl TrainingRun {
    /// Reads `dir` (config.toml, metrics.csv, and episodes.csv if it is there).
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let config = run_config::RunConfig::from_file(&dir.join("config.toml"))?;
        // Published runs keep config.toml and metrics.csv only (episodes.csv is megabytes).
        let episodes_csv = dir.join("episodes.csv");
        let episodes = if episodes_csv.is_file() {
            Table::read(&episodes_csv)?
        } else {
            Table::default()
        };
        let metrics = Table::read(&dir.join("metrics.csv"))?;
        let eval_curve = match (metrics.column("train_s"), metrics.column("eval_return")) {
            (Some(t), Some(r)) => t
                .into_iter()
                .zip(r)
                .filter(|(t, r)| t.is_finite() && r.is_finite())
                .collect(),
            _ => Vec::new(),
        };
        let name = dir
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            label: configuration_label(&name),
            eval_curve,
            dir: dir.to_path_buf(),
            method: Method::of(config.mahppo.algo.into()),
            seed: config.mahppo.seed,
            returns: episodes.column("return").unwrap_or_default(),
            wall_s: metrics
                .column("wall_s")
                .and_then(|c| c.last().copied())
                .unwrap_or(f64::NAN),
        })
    }
}

/// `fairness_carried` of a parsed summary.json and its 95% interval (value, low, high), if
/// it has it.
pub(crate) fn carried_fairness_in(summary: &serde_json::Value) -> Option<(f64, f64, f64)> {
    let c = &summary["fairness_carried"];
    Some((
        c["value"].as_f64()?,
        c["ci95_low"].as_f64()?,
        c["ci95_high"].as_f64()?,
    ))
}

/// `dir`/summary.json (written by `eval`), parsed, and its path for errors.
pub(crate) fn read_summary(dir: &Path) -> Result<(PathBuf, serde_json::Value), ExperimentError> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(ExperimentError::io(&path))?;
    let summary = serde_json::from_str(&text).map_err(|e| ExperimentError::Malformed {
        path: path.clone(),
        message: e.to_string(),
    })?;
    Ok((path, summary))
}

/// An evaluation directory (written by `eval`).
#[derive(Debug, Clone)]
pub struct EvalRun {
    /// The directory read.
    pub dir: PathBuf,
    /// The policy evaluated and whether its actions were sampled.
    pub method: Method,
    /// T, slots per episode of the evaluated scenario.
    pub slots: usize,
    /// The scenario evaluated (summary.json's `scenario`).
    pub scenario: swarm_env::Config,
    /// summary.json.
    pub summary: serde_json::Value,
    /// episodes.csv.
    pub episodes: Table,
    /// final_rates.csv (each episode's R̄_k(T)), absent in evaluations written before it.
    pub final_rates: Option<Vec<Vec<f64>>>,
}

impl EvalRun {
    /// Reads `dir`.
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let (path, summary) = read_summary(dir)?;
        let malformed = |message: String| ExperimentError::Malformed {
            path: path.clone(),
            message,
        };
        let scenario: swarm_env::Config = serde_json::from_value(summary["scenario"].clone())
            .map_err(|e| {
                malformed(format!(
                    "`scenario`: {e} (written by an older eval? evaluate again)"
                ))
            })?;
        // A sampling evaluation is its own series, never pooled with the mode.
        let name = summary["method"].as_str().unwrap_or("");
        let sampled = summary["stochastic"].as_bool().unwrap_or(false);
        let method = Method::parse(name, sampled)
            .ok_or_else(|| malformed(format!("`method`: unknown method {name:?}")))?;
        let rates_path = dir.join("final_rates.csv");
        let final_rates = if rates_path.is_file() {
            let table = Table::read(&rates_path)?;
            let rows: Vec<Vec<f64>> = table.rows.iter().map(|r| r[1..].to_vec()).collect();
            if rows.iter().flatten().any(|r| !r.is_finite()) {
                return Err(ExperimentError::Malformed {
                    path: rates_path,
                    message: "a rate that is not a finite number".into(),
                });
            }
            Some(rows)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            method,
            slots: summary["slots_per_episode"].as_u64().unwrap_or(0) as usize,
            episodes: Table::read(&dir.join("episodes.csv"))?,
            scenario,
            summary,
            final_rates,
        })
    }

    /// `fairness_carried` and its 95% interval (value, low, high), if the evaluation has it.
    pub fn carried_fairness(&self) -> Option<(f64, f64, f64)> {
        carried_fairness_in(&self.summary)
    }

    /// Several evaluations of one method and T (e.g. one per training seed) as one: their
    /// episodes pooled, the statistics recomputed over all of them.
    pub fn pool(evals: &[&EvalRun]) -> EvalRun {
        let first = evals[0];
        let mut episodes = first.episodes.clone();
        for e in &evals[1..] {
            if e.episodes.names == episodes.names {
                episodes.rows.extend(e.episodes.rows.iter().cloned());
            }
        }
        let mut summary = first.summary.clone();
        let mut metrics = serde_json::Map::new();
        for name in episodes.names.iter().filter(|n| *n != "episode") {
            let values = episodes.column(name).unwrap_or_default();
            let stat = crate::eval::Stat::of(&values);
            metrics.insert(
                name.clone(),
                serde_json::to_value(stat).expect("serialises"),
            );
        }
        summary["metrics"] = serde_json::Value::Object(metrics);
        summary["episodes"] = serde_json::json!(episodes.rows.len());
        summary["pooled_evaluations"] = serde_json::json!(evals.len());
        // The carried fairness of the pooled episodes, when every evaluation kept its rates.
        let final_rates: Option<Vec<Vec<f64>>> = evals
            .iter()
            .map(|e| e.final_rates.clone())
            .collect::<Option<Vec<_>>>()
            .map(|all| all.concat());
        summary["fairness_carried"] = match &final_rates {
            Some(rates) => serde_json::to_value(swarm_env::carried_fairness_with_ci(
                rates,
                swarm_env::fairness::CARRIED_FAIRNESS_RESAMPLES,
                0,
            ))
            .expect("serialises"),
            None => serde_json::Value::Null,
        };
        EvalRun {
            dir: first.dir.clone(),
            method: first.method,
            slots: first.slots,
            scenario: first.scenario.clone(),
            summary,
            episodes,
            final_rates,
        }
    }

    /// mean and 95% CI half-width of a metric.
    pub fn stat(&self, metric: &str) -> (f64, f64) {
        let m = &self.summary["metrics"][metric];
        (
            m["mean"].as_f64().unwrap_or(f64::NAN),
            m["ci95"].as_f64().unwrap_or(f64::NAN),
        )
    }
}

fn color_of(method: &Method) -> RGBColor {
    match (method.kind, method.sampled) {
        (Kind::Mahppo, false) => RGBColor(31, 119, 180),
        (Kind::Hppo, false) => RGBColor(255, 127, 14),
        (Kind::Exploration, false) => RGBColor(44, 160, 44),
        (Kind::Random, _) => RGBColor(127, 127, 127),
        (Kind::Heuristic, _) => RGBColor(214, 39, 40),
        (Kind::HeuristicLoiter, _) => RGBColor(140, 86, 75),
        (Kind::Mahppo, true) => RGBColor(23, 190, 207),
        (Kind::Hppo, true) => RGBColor(188, 189, 34),
        (Kind::Exploration, true) => RGBColor(148, 103, 189),
    }
}

const T_COLORS: [RGBColor; 6] = [
    RGBColor(68, 1, 84),
    RGBColor(59, 82, 139),
    RGBColor(33, 145, 140),
    RGBColor(94, 201, 98),
    RGBColor(200, 170, 0),
    RGBColor(214, 39, 40),
];

/// The average of the five nearest values at each point (Fig. 3's smoothing).
pub fn smooth5(values: &[f64]) -> Vec<f64> {
    let n = values.len();
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(2).min(n.saturating_sub(5));
            let hi = (lo + 5).min(n);
            values[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

type DrawResult = Result<(), String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws with `$draw` (a closure taking `&DrawingArea`) into `$stem.png` and `$stem.svg`.
macro_rules! render {
    ($stem:expr, $size:expr, $draw:expr) => {
        (|| -> Result<(), String> {
            let png = format!("{}.png", $stem.display());
            let svg = format!("{}.svg", $stem.display());
            {
                let root = BitMapBackend::new(&png, $size).into_drawing_area();
                root.fill(&WHITE).map_err(err)?;
                ($draw)(&root)?;
                root.present().map_err(err)?;
            }
            {
                let root = SVGBackend::new(&svg, $size).into_drawing_area();
                root.fill(&WHITE).map_err(err)?;
                ($draw)(&root)?;
                root.present().map_err(err)?;
            }
            Ok(())
        })()
    };
}

type Chart2d<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A 2D chart with the report's caption, margins and label areas.
fn chart_2d<'a, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
) -> Result<Chart2d<'a, DB>, String> {
    ChartBuilder::on(root)
        .caption(title, (FONT_NAME, 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(err)
}

/// Axes, tick labels and a light grid.
fn draw_mesh<DB: DrawingBackend>(chart: &mut Chart2d<'_, DB>, x: &str, y: &str) -> DrawResult {
    chart
        .configure_mesh()
        .x_desc(x)
        .y_desc(y)
        .label_style((FONT_NAME, 17))
        .axis_desc_style((FONT_NAME, 19))
        .light_line_style(BLACK.mix(0.06))
        .draw()
        .map_err(err)
}

/// The legend box.
fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart2d<'a, DB>,
    position: SeriesLabelPosition,
    font: u32,
) -> DrawResult {
    chart
        .configure_series_labels()
        .label_font((FONT_NAME, font))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(position)
        .draw()
        .map_err(err)
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// The outline of the seeds' min–max band over the first `len` episodes: the upper edge
/// forwards, the lower edge back.
fn seed_band(curves: &[Vec<f64>], len: usize) -> Vec<(f64, f64)> {
    let at = |i: usize| curves.iter().map(move |c| c[i]);
    let upper = (0..len).map(|i| (i as f64, at(i).fold(f64::NEG_INFINITY, f64::max)));
    let lower = (0..len)
        .rev()
        .map(|i| (i as f64, at(i).fold(f64::INFINITY, f64::min)));
    upper.chain(lower).collect()
}

/// The running mean of `values` over `window` points (fewer if there are fewer), at each
/// point from the first full window on.
fn running_mean(values: &[f64], window: usize) -> Vec<(f64, f64)> {
    let window = window.min(values.len().max(1));
    (window - 1..values.len())
        .map(|i| {
            let s = &values[i + 1 - window..=i];
            (i as f64, s.iter().sum::<f64>() / window as f64)
        })
        .collect()
}

fn training_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &[TrainingRun],
) -> DrawResult {
    let mut by_method: BTreeMap<Method, Vec<Vec<f64>>> = BTreeMap::new();
    for r in runs {
        by_method
            .entry(r.method)
            .or_default()
            .push(smooth5(&r.returns));
    }
    let n = by_method
        .values()
        .flat_map(|v| v.iter().map(Vec::len))
        .max()
        .unwrap_or(1);
    let (lo, hi) = bounds(by_method.values().flatten().flatten().copied());
    let mut chart = chart_2d(
        root,
        "Training: episode return (thin: smoothed over 5; thick: 100-episode mean)",
        0f64..n as f64,
        lo..hi,
    )?;
    draw_mesh(&mut chart, "episode", "total return")?;
    for (method, curves) in &by_method {
        let color = color_of(method);
        let len = curves.iter().map(Vec::len).min().unwrap_or(0);
        let mean: Vec<f64> = (0..len)
            .map(|i| curves.iter().map(|c| c[i]).sum::<f64>() / curves.len() as f64)
            .collect();
        if curves.len() > 1 {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    seed_band(curves, len),
                    color.mix(0.18).filled(),
                )))
                .map_err(err)?;
        }
        let label = if curves.len() > 1 {
            format!(
                "{} (mean of {} seeds, band: min–max)",
                method.display_name(),
                curves.len()
            )
        } else {
            method.display_name()
        };
        chart
            .draw_series(LineSeries::new(
                mean.iter().enumerate().map(|(i, &v)| (i as f64, v)),
                color.mix(0.55).stroke_width(1),
            ))
            .map_err(err)?;
        // A 100-episode running mean on top, so the trend reads through the noise.
        let trend = running_mean(&mean, 100);
        chart
            .draw_series(LineSeries::new(trend, color.stroke_width(3)))
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 18)
}

fn histogram<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    evals: &[&EvalRun],
    metric: &str,
    title: &str,
    x_desc: &str,
) -> DrawResult {
    let columns: Vec<(Method, Vec<f64>)> = evals
        .iter()
        .map(|e| (e.method, e.episodes.column(metric).unwrap_or_default()))
        .collect();
    let (lo, hi) = bounds(columns.iter().flat_map(|(_, c)| c.iter().copied()));
    let bins = 30usize;
    let width = (hi - lo) / bins as f64;
    let counts: Vec<Vec<usize>> = columns
        .iter()
        .map(|(_, c)| {
            let mut h = vec![0; bins];
            for &v in c.iter().filter(|v| v.is_finite()) {
                h[(((v - lo) / width) as usize).min(bins - 1)] += 1;
            }
            h
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1) as f64 * 1.1;
    let mut chart = chart_2d(root, title, lo..hi, 0f64..top)?;
    draw_mesh(&mut chart, x_desc, "episodes")?;
    for ((method, values), h) in columns.iter().zip(&counts) {
        let color = color_of(method);
        chart
            .draw_series(h.iter().enumerate().filter(|(_, &c)| c > 0).map(|(i, &c)| {
                let x0 = lo + i as f64 * width;
                Rectangle::new(
                    [(x0, 0.0), (x0 + width, c as f64)],
                    color.mix(0.45).filled(),
                )
            }))
            .map_err(err)?
            .label(format!(
                "{} (mean {:.2})",
                method.display_name(),
                values.iter().sum::<f64>() / values.len().max(1) as f64
            ))
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 18, y + 6)], color.mix(0.6).filled())
            });
        chart
            .draw_series(h.iter().enumerate().filter(|(_, &c)| c > 0).map(|(i, &c)| {
                let x0 = lo + i as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], color.stroke_width(1))
            }))
            .map_err(err)?;
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 18)
}

fn cdf<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    series: &[(String, RGBColor, Vec<f64>)],
    title: &str,
    x_desc: &str,
) -> DrawResult {
    let (lo, hi) = bounds(series.iter().flat_map(|(_, _, v)| v.iter().copied()));
    let mut chart = chart_2d(root, title, lo..hi, 0f64..1.02)?;
    draw_mesh(&mut chart, x_desc, "CDF")?;
    for (label, color, values) in series {
        let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len().max(1) as f64;
        let mut points = vec![(lo, 0.0)];
        for (i, &v) in sorted.iter().enumerate() {
            points.push((v, i as f64 / n));
            points.push((v, (i + 1) as f64 / n));
        }
        points.push((hi, 1.0));
        let color = *color;
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(err)?
            .label(label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, 18)
}

/// One episode's tracks: UAV (x, y, h) per slot, GU (x, y) per slot, obstructed squares.
#[derive(Debug, Clone, Default)]
pub struct Tracks {
    /// Per UAV.
    pub uavs: Vec<Vec<(f64, f64, f64)>>,
    /// Per GU.
    pub gus: Vec<Vec<(f64, f64)>>,
    /// (x_min, y_min, side).
    pub areas: Vec<(f64, f64, f64)>,
}

impl Tracks {
    /// Episode `episode` of a `trajectories.csv`.
    pub fn read(path: &Path, episode: u64) -> Result<Self, ExperimentError> {
        let t = Table::read(path)?;
        let col = |n: &str| t.names.iter().position(|c| c == n);
        let (Some(ep), Some(idx), Some(x), Some(y), Some(h), Some(side)) = (
            col("episode"),
            col("index"),
            col("x_m"),
            col("y_m"),
            col("h_m"),
            col("side_m"),
        ) else {
            return Err(ExperimentError::Malformed {
                path: path.to_path_buf(),
                message: "not a trajectories.csv".into(),
            });
        };
        let kinds = t.text.get("kind").cloned().unwrap_or_default();
        let mut tracks = Tracks::default();
        for (row, kind) in t.rows.iter().zip(&kinds) {
            if row[ep] as u64 != episode {
                continue;
            }
            let i = row[idx] as usize;
            match kind.as_str() {
                "uav" => {
                    tracks.uavs.resize(tracks.uavs.len().max(i + 1), Vec::new());
                    tracks.uavs[i].push((row[x], row[y], row[h]));
                }
                "gu" => {
                    tracks.gus.resize(tracks.gus.len().max(i + 1), Vec::new());
                    tracks.gus[i].push((row[x], row[y]));
                }
                "area" => tracks.areas.push((row[x], row[y], row[side])),
                _ => {}
            }
        }
        Ok(tracks)
    }
}

fn top_view<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    tracks: &Tracks,
    area_m: (f64, f64),
    title: &str,
) -> DrawResult {
    let mut chart = chart_2d(root, title, 0f64..area_m.0, 0f64..area_m.1)?;
    draw_mesh(&mut chart, "x (m)", "y (m)")?;
    chart
        .draw_series(tracks.areas.iter().map(|&(x, y, s)| {
            Rectangle::new(
                [(x, y), (x + s, y + s)],
                RGBColor(150, 150, 150).mix(0.45).filled(),
            )
        }))
        .map_err(err)?
        .label("obstructed area")
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 6), (x + 18, y + 6)],
                RGBColor(150, 150, 150).filled(),
            )
        });
    let gu_color = RGBColor(60, 60, 60);
    for (k, g) in tracks.gus.iter().enumerate() {
        let s = chart
            .draw_series(LineSeries::new(
                g.iter().copied(),
                gu_color.mix(0.7).stroke_width(1),
            ))
            .map_err(err)?;
        if k == 0 {
            s.label("GU tracks (dot: end)").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], gu_color.stroke_width(1))
            });
        }
        if let Some(&end) = g.last() {
            chart
                .draw_series(std::iter::once(Circle::new(end, 3, gu_color.filled())))
                .map_err(err)?;
        }
    }
    for (m, u) in tracks.uavs.iter().enumerate() {
        let color = T_COLORS[(m * 2 + 1) % T_COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                u.iter().map(|p| (p.0, p.1)),
                color.stroke_width(3),
            ))
            .map_err(err)?
            .label(format!("UAV {m} (square: start, triangle: end)"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        if let (Some(a), Some(b)) = (u.first(), u.last()) {
            chart
                .draw_series([EmptyElement::at((a.0, a.1))
                    + Rectangle::new([(-5, -5), (5, 5)], color.filled())])
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(TriangleMarker::new(
                    (b.0, b.1),
                    8,
                    color.filled(),
                )))
                .map_err(err)?;
        }
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 15)
}

fn view_3d<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    tracks: &Tracks,
    area_m: (f64, f64),
    ceiling_m: f64,
    title: &str,
) -> DrawResult {
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT_NAME, 24))
        .margin(20)
        .build_cartesian_3d(0f64..area_m.0, 0f64..ceiling_m, 0f64..area_m.1)
        .map_err(err)?;
    chart.with_projection(|mut p| {
        p.pitch = 0.45;
        p.yaw = 0.6;
        p.scale = 0.85;
        p.into_matrix()
    });
    chart
        .configure_axes()
        .label_style((FONT_NAME, 14))
        .light_grid_style(BLACK.mix(0.08))
        .max_light_lines(4)
        .draw()
        .map_err(err)?;
    // Ground: obstructed squares and GU tracks at h = 0 (x, h, y axes).
    for &(x, y, s) in &tracks.areas {
        chart
            .draw_series(std::iter::once(Polygon::new(
                vec![
                    (x, 0.0, y),
                    (x + s, 0.0, y),
                    (x + s, 0.0, y + s),
                    (x, 0.0, y + s),
                ],
                RGBColor(150, 150, 150).mix(0.5).filled(),
            )))
            .map_err(err)?;
    }
    for g in &tracks.gus {
        chart
            .draw_series(LineSeries::new(
                g.iter().map(|&(x, y)| (x, 0.0, y)),
                RGBColor(60, 60, 60).mix(0.7),
            ))
            .map_err(err)?;
    }
    for (m, u) in tracks.uavs.iter().enumerate() {
        let color = T_COLORS[(m * 2 + 1) % T_COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                u.iter().map(|&(x, y, h)| (x, h, y)),
                color.stroke_width(3),
            ))
            .map_err(err)?
            .label(format!("UAV {m}"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
        // Drop lines from the start and end down to the ground, for depth.
        for &(x, y, h) in [u.first(), u.last()].into_iter().flatten() {
            chart
                .draw_series(LineSeries::new(
                    [(x, 0.0, y), (x, h, y)],
                    color.mix(0.5).stroke_width(1),
                ))
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .label_font((FONT_NAME, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(err)
}

/// A reference drawn as a horizontal band in the time-to-heuristic figure: an evaluation's
/// mean return ± its 95% interval, named by the policy it evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// summary.json's `policy` (e.g. `heuristic-fair:0.7`).
    pub label: String,
    /// Mean return.
    pub mean: f64,
    /// Half-width of its 95% confidence interval.
    pub ci95: f64,
}

impl Band {
    /// From an evaluation directory's summary.json (any policy, heuristic-fair included).
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let (path, v) = read_summary(dir)?;
        let malformed = |message: String| ExperimentError::Malformed {
            path: path.clone(),
            message,
        };
        let stat = &v["metrics"]["return"];
        match (
            v["policy"].as_str(),
            stat["mean"].as_f64(),
            stat["ci95"].as_f64(),
        ) {
            (Some(label), Some(mean), Some(ci95)) => Ok(Self {
                label: label.to_string(),
                mean,
                ci95,
            }),
            _ => Err(malformed(
                "needs `policy` and `metrics.return.mean`/`ci95` (written by eval)".into(),
            )),
        }
    }
}

/// Evaluation return against training minutes: a line per run (colour by configuration), and
/// the reference evaluations as horizontal bands.
fn time_to_heuristic<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    runs: &[&TrainingRun],
    bands: &[Band],
) -> DrawResult {
    let minutes = runs
        .iter()
        .flat_map(|r| r.eval_curve.iter().map(|&(t, _)| t / 60.0))
        .fold(0.0f64, f64::max)
        .max(1.0);
    let (lo, hi) = bounds(
        runs.iter()
            .flat_map(|r| r.eval_curve.iter().map(|&(_, v)| v))
            .chain(
                bands
                    .iter()
                    .flat_map(|b| [b.mean - b.ci95, b.mean + b.ci95]),
            ),
    );
    let mut chart = chart_2d(
        root,
        "Evaluation return during training against training time",
        0f64..minutes * 1.02,
        lo..hi,
    )?;
    draw_mesh(
        &mut chart,
        "training wall-clock time (min, evaluations excluded)",
        "evaluation return (mode, mean over its episodes)",
    )?;
    for (i, b) in bands.iter().enumerate() {
        let color = BAND_COLORS[i % BAND_COLORS.len()];
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(0.0, b.mean - b.ci95), (minutes * 1.02, b.mean + b.ci95)],
                color.mix(0.2).filled(),
            )))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, b.mean), (minutes * 1.02, b.mean)],
                color.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!("{} (mean ± 95% CI)", b.label))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
            });
    }
    let mut labels: Vec<&str> = runs.iter().map(|r| r.label.as_str()).collect();
    labels.sort_unstable();
    labels.dedup();
    for (i, label) in labels.iter().enumerate() {
        let color = T_COLORS[i % T_COLORS.len()];
        let of_label: Vec<&&TrainingRun> = runs.iter().filter(|r| r.label == *label).collect();
        for (j, r) in of_label.iter().enumerate() {
            let series = chart
                .draw_series(LineSeries::new(
                    r.eval_curve.iter().map(|&(t, v)| (t / 60.0, v)),
                    color.stroke_width(2),
                ))
                .map_err(err)?;
            if j == 0 {
                let n = of_label.len();
                let name = if n > 1 {
                    format!("{label} ({n} seeds, a line each)")
                } else {
                    format!("{label} (seed {})", r.seed)
                };
                series.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
                });
            }
        }
    }
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 16)
}

/// The references' colours in the time-to-heuristic figure.
const BAND_COLORS: [RGBColor; 4] = [
    RGBColor(140, 86, 75),
    RGBColor(214, 39, 40),
    RGBColor(127, 127, 127),
    RGBColor(255, 127, 14),
];

/// What the report is made of.
#[derive(Debug, Clone)]
pub struct ReportInput {
    /// Training runs.
    pub runs: Vec<TrainingRun>,
    /// Evaluations.
    pub evals: Vec<EvalRun>,
    /// References for the time-to-heuristic figure (drawn only if a run evaluated during
    /// training).
    pub bands: Vec<Band>,
    /// Evaluations drawn as the return–fairness frontier (heuristic-fair's margins and
    /// learned policies at their hold-back margins), with its table.
    pub frontier: Vec<FrontierPoint>,
    /// Extra markdown to put under "Findings" (hand-written analysis).
    pub notes: Option<String>,
}

/// The paper's Sec. IV figures: (method, mean return, mean fairness, mean energy kJ).
pub const PAPER: [(Kind, f64, f64, f64); 3] = [
    (Kind::Mahppo, 4.60, 0.9888, 14.88),
    (Kind::Hppo, 2.82, 0.9887, 19.86),
    (Kind::Exploration, 2.80, 0.9808, 19.88),
];

/// The paper's Table 2: energy efficiency (kbit/J) for T = 40 … 80.
pub const PAPER_EE: [(usize, f64); 5] = [
    (40, 0.0978),
    (50, 0.0984),
    (60, 0.1024),
    (70, 0.0961),
    (80, 0.0979),
];

const MAHPPO: Method = Method::of(Kind::Mahppo);
const HPPO: Method = Method::of(Kind::Hppo);
const HEURISTIC: Method = Method::of(Kind::Heuristic);

/// Writes every figure and `report.md` into `out`; returns the figure stems written.
pub fn write_report(input: &ReportInput, out: &Path) -> Result<Vec<String>, ExperimentError> {
    crate::check_output_dir(out)?;
    std::fs::create_dir_all(out).map_err(ExperimentError::io(out))?;
    let _ = plotters::style::register_font(FONT_NAME, FontStyle::Normal, FONT);
    let mut figures = Vec::new();
    let with_episodes: Vec<TrainingRun> = input
        .runs
        .iter()
        .filter(|r| !r.returns.is_empty())
        .cloned()
        .collect();
    if !with_episodes.is_empty() {
        render!(out.join("training_return"), FIGURE_SIZE, |root| {
            training_curves(root, &with_episodes)
        })
        .map_err(|e| fail("training curves", e))?;
        figures.push("training_return".to_string());
    }
    let evaluated: Vec<&TrainingRun> = input
        .runs
        .iter()
        .filter(|r| !r.eval_curve.is_empty())
        .collect();
    if !evaluated.is_empty() {
        render!(out.join("time_to_heuristic"), FIGURE_SIZE, |root| {
            time_to_heuristic(root, &evaluated, &input.bands)
        })
        .map_err(|e| fail("time to heuristic", e))?;
        figures.push("time_to_heuristic".to_string());
    }
    if !input.frontier.is_empty() {
        render!(out.join("frontier"), FIGURE_SIZE, |root| {
            frontier::figure(root, &input.frontier)
        })
        .map_err(|e| fail("frontier", e))?;
        figures.push("frontier".to_string());
    }
    let pooled = pool_by_method_and_t(&input.evals);
    let main_t = most_common_t(&input.evals);
    let main: Vec<&EvalRun> = pooled.iter().filter(|e| e.slots == main_t).collect();
    if !main.is_empty() {
        distribution_figures(&main, out)?;
        figures.extend(["hist_return", "hist_energy", "cdf_fairness"].map(String::from));
    }
    // The T sweep: MAHPPO-AM evaluations at several T.
    let sweep: Vec<&EvalRun> = pooled.iter().filter(|e| e.method == MAHPPO).collect();
    if sweep.len() > 1 {
        sweep_figure(&sweep, out)?;
        figures.push("cdf_energy_efficiency".into());
    }
    // Trajectories of episode 0 of the best learned evaluation.
    let traj_eval = main
        .iter()
        .find(|e| e.method == MAHPPO)
        .or_else(|| main.first())
        .copied();
    if let Some(e) = traj_eval {
        if trajectory_figures(e, out)? {
            figures.extend(["trajectory_top", "trajectory_3d"].map(String::from));
        }
    }
    let md = markdown(input, &main, &sweep, &figures);
    let path = out.join("report.md");
    std::fs::write(&path, md).map_err(ExperimentError::io(&path))?;
    Ok(figures)
}

/// Pixels of the charts (the trajectory views have their own).
const FIGURE_SIZE: (u32, u32) = (1100, 680);

fn fail(figure: &'static str, message: String) -> ExperimentError {
    ExperimentError::Draw { figure, message }
}

/// The T of the main evaluations: the most common one (60 on a tie).
fn most_common_t(evals: &[EvalRun]) -> usize {
    let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
    for e in evals {
        *counts.entry(e.slots).or_default() += 1;
    }
    counts
        .into_iter()
        .max_by_key(|&(t, c)| (c, t == 60))
        .map_or(60, |(t, _)| t)
}

/// One pooled evaluation per (method, T), in the report's method order.
fn pool_by_method_and_t(evals: &[EvalRun]) -> Vec<EvalRun> {
    let mut groups: BTreeMap<(Method, usize), Vec<&EvalRun>> = BTreeMap::new();
    for e in evals {
        groups.entry((e.method, e.slots)).or_default().push(e);
    }
    groups.values().map(|g| EvalRun::pool(g)).collect()
}

/// Return and energy histograms (of the learned methods, if any) and the fairness CDF.
fn distribution_figures(main: &[&EvalRun], out: &Path) -> Result<(), ExperimentError> {
    let learned: Vec<&EvalRun> = main
        .iter()
        .copied()
        .filter(|e| e.method.kind.is_learned() && !e.method.sampled)
        .collect();
    let hist_set = if learned.is_empty() {
        main.to_vec()
    } else {
        learned
    };
    render!(out.join("hist_return"), FIGURE_SIZE, |root| histogram(
        root,
        &hist_set,
        "return",
        "Evaluation: total return per episode",
        "total return"
    ))
    .map_err(|e| fail("return histogram", e))?;
    render!(out.join("hist_energy"), FIGURE_SIZE, |root| histogram(
        root,
        &hist_set,
        "energy_kj",
        "Evaluation: energy per episode",
        "energy (kJ)"
    ))
    .map_err(|e| fail("energy histogram", e))?;
    let fairness: Vec<(String, RGBColor, Vec<f64>)> = main
        .iter()
        .map(|e| {
            (
                e.method.display_name(),
                color_of(&e.method),
                e.episodes.column("final_fairness").unwrap_or_default(),
            )
        })
        .collect();
    render!(out.join("cdf_fairness"), FIGURE_SIZE, |root| cdf(
        root,
        &fairness,
        "Evaluation: CDF of the final fairness index",
        "Jain's fairness index"
    ))
    .map_err(|e| fail("fairness CDF", e))
}

/// The CDF of MAHPPO-AM's energy efficiency at every evaluated T.
fn sweep_figure(sweep: &[&EvalRun], out: &Path) -> Result<(), ExperimentError> {
    let series: Vec<(String, RGBColor, Vec<f64>)> = sweep
        .iter()
        .enumerate()
        .map(|(i, e)| {
            (
                format!("T = {} s", e.slots),
                T_COLORS[i % T_COLORS.len()],
                e.episodes.column("energy_efficiency").unwrap_or_default(),
            )
        })
        .collect();
    render!(out.join("cdf_energy_efficiency"), FIGURE_SIZE, |root| cdf(
        root,
        &series,
        "MAHPPO-AM: CDF of the energy efficiency for several T",
        "energy efficiency (bit/Hz/J)"
    ))
    .map_err(|e| fail("energy-efficiency CDF", e))
}

/// Top and 3D views of episode 0 of `e`, drawn on the evaluated scenario's area; `false` if
/// the evaluation has no trajectories.
fn trajectory_figures(e: &EvalRun, out: &Path) -> Result<bool, ExperimentError> {
    let path = e.dir.join("trajectories.csv");
    if !path.is_file() {
        return Ok(false);
    }
    let tracks = Tracks::read(&path, 0)?;
    let env = &e.scenario;
    let area = (env.area_x_m, env.area_y_m);
    let name = e.method.display_name();
    render!(out.join("trajectory_top"), (900, 900), |root| top_view(
        root,
        &tracks,
        area,
        &format!("{name}: evaluation episode 0 from above")
    ))
    .map_err(|er| fail("top view", er))?;
    render!(out.join("trajectory_3d"), (1000, 800), |root| view_3d(
        root,
        &tracks,
        area,
        env.ceiling_m,
        &format!("{name}: evaluation episode 0 in 3D (x, h, y)")
    ))
    .map_err(|er| fail("3D view", er))?;
    Ok(true)
}

fn markdown(
    input: &ReportInput,
    main: &[&EvalRun],
    sweep: &[&EvalRun],
    figures: &[String],
) -> String {
    let mut md = String::new();
    header_md(&mut md, input, main);
    paper_md(&mut md, main);
    every_metric_md(&mut md, main);
    verdicts_md(&mut md, main);
    sweep_md(&mut md, sweep);
    if !input.frontier.is_empty() {
        frontier::markdown(&mut md, &input.frontier);
    }
    runs_md(&mut md, &input.runs);
    figures_md(&mut md, figures);
    md
}

/// Title, provenance, the energy reading and the findings.
fn header_md(md: &mut String, input: &ReportInput, main: &[&EvalRun]) {
    md.push_str("# Results: MAHPPO-AM and baselines on the paper's scenario\n\n");
    let _ = writeln!(
        md,
        "Generated by `cargo run --release -p experiments --bin report` from {} training run(s) and {} evaluation(s). \
         Evaluations: {} episodes per method (seeds disjoint from training), deterministic policies \
         (mode of each distribution); evaluations of one method and T (one per training \
         seed) are pooled; ± is the 95% confidence interval of the mean.\n",
        input.runs.len(),
        input.evals.len(),
        main.first().and_then(|e| e.summary["episodes"].as_u64()).unwrap_or(0)
    );
    if let Some(e) = main.first() {
        let _ = writeln!(
            md,
            "Energy reading (SPEC §5): `acceleration_energy = \"{}\"`.\n",
            e.scenario.acceleration_energy.name()
        );
    }
    if let Some(notes) = &input.notes {
        md.push_str("## Findings\n\n");
        md.push_str(notes.trim());
        md.push_str("\n\n");
    }
}

/// The paper's Section IV table beside ours.
fn paper_md(md: &mut String, main: &[&EvalRun]) {
    md.push_str("## Paper vs this project\n\n| method | return (paper) | return (ours) | fairness (paper) | fairness (ours) | fairness carried (ours) | energy kJ (paper) | energy kJ (ours) |\n|---|---|---|---|---|---|---|---|\n");
    for kind in Kind::ALL {
        let paper = PAPER.iter().find(|p| p.0 == kind);
        let ours = main.iter().find(|e| e.method == Method::of(kind));
        if paper.is_none() && ours.is_none() {
            continue;
        }
        let p = |f: fn(&(Kind, f64, f64, f64)) -> f64, digits: usize| {
            paper.map_or("—".to_string(), |p| format!("{:.*}", digits, f(p)))
        };
        let o = |metric: &str, digits: usize| {
            ours.map_or("—".to_string(), |e| {
                let (mean, ci) = e.stat(metric);
                format!("{mean:.digits$} ± {ci:.digits$}")
            })
        };
        let carried = ours
            .and_then(|e| e.carried_fairness())
            .map_or("—".to_string(), |(v, lo, hi)| {
                format!("{v:.4} [{lo:.4}, {hi:.4}]")
            });
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            kind.display_name(),
            p(|p| p.1, 2),
            o("return", 2),
            p(|p| p.2, 4),
            o("final_fairness", 4),
            carried,
            p(|p| p.3, 2),
            o("energy_kj", 2)
        );
    }
    md.push_str("\nFairness is Jain's index at the end of the episode (eq. 11), energy the swarm's propulsion energy per episode. Fairness carried is Jain's index over every GU's cumulative rate summed over all evaluation episodes, as if R̄_k were never reset between them (SPEC §8), ± 1.96 bootstrap standard errors (episodes resampled whole, at most 1): the figure the paper's 0.98–0.99 compare with, at equal numbers of episodes only (it rises towards 1 as episodes are added).\n\n");
}

/// Every metric of every pooled evaluation.
fn every_metric_md(md: &mut String, main: &[&EvalRun]) {
    md.push_str("## Evaluation, every metric\n\n| method | T | return | final fairness | mean fairness | energy (kJ) | energy efficiency (bit/Hz/J) | sum rate | interventions |\n|---|---|---|---|---|---|---|---|---|\n");
    for e in main {
        let f = |metric: &str, d: usize| {
            let (m, c) = e.stat(metric);
            format!("{m:.d$} ± {c:.d$}")
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            e.method.display_name(),
            e.slots,
            f("return", 3),
            f("final_fairness", 4),
            f("mean_fairness", 4),
            f("energy_kj", 2),
            f("energy_efficiency", 4),
            f("sum_rate", 1),
            f("interventions_total", 1)
        );
    }
}

/// MAHPPO-AM against the heuristic (return) and HPPO (energy).
fn verdicts_md(md: &mut String, main: &[&EvalRun]) {
    if let (Some(mahppo), Some(heuristic)) = (
        main.iter().find(|e| e.method == MAHPPO),
        main.iter().find(|e| e.method == HEURISTIC),
    ) {
        let (a, ac) = mahppo.stat("return");
        let (b, bc) = heuristic.stat("return");
        let verdict = if a - ac > b + bc {
            "beats"
        } else if a + ac < b - bc {
            "does not beat"
        } else {
            "is not distinguishable from"
        };
        let _ = writeln!(
            md,
            "\nOn return, MAHPPO-AM ({a:.2} ± {ac:.2}) {verdict} the heuristic ({b:.2} ± {bc:.2})."
        );
    }
    if let (Some(mahppo), Some(hppo)) = (
        main.iter().find(|e| e.method == MAHPPO),
        main.iter().find(|e| e.method == HPPO),
    ) {
        let (a, _) = mahppo.stat("energy_kj");
        let (b, _) = hppo.stat("energy_kj");
        let _ = writeln!(
            md,
            "MAHPPO-AM uses {:.1}% {} energy than HPPO (paper: 25% less).",
            ((a - b) / b * 100.0).abs(),
            if a < b { "less" } else { "more" }
        );
    }
}

/// Energy efficiency against T (Table II).
fn sweep_md(md: &mut String, sweep: &[&EvalRun]) {
    if !sweep.is_empty() {
        md.push_str("\n## Energy efficiency vs T (MAHPPO-AM)\n\n| T (s) | ours (bit/Hz/J) | paper (kbit/J) |\n|---|---|---|\n");
        for e in sweep {
            let (m, c) = e.stat("energy_efficiency");
            let paper = PAPER_EE
                .iter()
                .find(|p| p.0 == e.slots)
                .map_or("—".to_string(), |p| format!("{:.4}", p.1));
            let _ = writeln!(md, "| {} | {m:.4} ± {c:.4} | {paper} |", e.slots);
        }
        md.push_str("\nOurs is SPEC §6's η per unit bandwidth (bit/Hz/J); the paper reports kbit/J, so compare the shape across T, not the values.\n");
    }
}

/// The training runs.
fn runs_md(md: &mut String, runs: &[TrainingRun]) {
    if !runs.is_empty() {
        md.push_str("\n## Training runs\n\n| method | seed | episodes | mean return, first 100 | mean return, last 100 | wall time (s) | run |\n|---|---|---|---|---|---|---|\n");
        let mut runs: Vec<&TrainingRun> = runs.iter().collect();
        runs.sort_by_key(|r| (r.method, r.seed));
        for r in runs {
            let n = r.returns.len();
            // A published run without episodes.csv has no per-episode returns.
            let mean = |s: &[f64]| {
                if s.is_empty() {
                    "—".to_string()
                } else {
                    format!("{:.3}", s.iter().sum::<f64>() / s.len() as f64)
                }
            };
            let _ = writeln!(
                md,
                "| {} | {} | {n} | {} | {} | {:.0} | `{}` |",
                r.method.display_name(),
                r.seed,
                mean(&r.returns[..n.min(100)]),
                mean(&r.returns[n.saturating_sub(100)..]),
                r.wall_s,
                r.dir
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default()
            );
        }
    }
}

/// The figures with their captions.
fn figures_md(md: &mut String, figures: &[String]) {
    md.push_str("\n## Figures\n\n");
    let captions: BTreeMap<&str, &str> = [
        ("training_return", "Training curves (Fig. 3)"),
        (
            "time_to_heuristic",
            "Evaluation return during training against training minutes, with the references",
        ),
        (
            "frontier",
            "Return against final fairness: heuristic-fair's margins and learned policies at their hold-back margins",
        ),
        ("hist_return", "Histogram of the evaluation return (Fig. 4)"),
        ("hist_energy", "Histogram of the evaluation energy (Fig. 9)"),
        ("cdf_fairness", "CDF of the final fairness (Fig. 8)"),
        (
            "cdf_energy_efficiency",
            "CDF of the energy efficiency for several T (Fig. 7)",
        ),
        ("trajectory_3d", "Trajectories in 3D (Fig. 5)"),
        (
            "trajectory_top",
            "Trajectories from above, obstructed areas grey (Fig. 6)",
        ),
    ]
    .into_iter()
    .collect();
    for f in figures {
        let caption = captions.get(f.as_str()).copied().unwrap_or(f.as_str());
        let _ = writeln!(
            md,
            "### {caption}\n\n![{caption}]({f}.png)\n\n([SVG]({f}.svg))\n"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::smooth5;

    #[test]
    fn smoothing_averages_the_five_nearest_values() {
        let v = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0];
        let s = smooth5(&v);
        assert_eq!(s[3], 30.0);
        assert_eq!(s[0], 20.0, "edges use the first five");
        assert_eq!(s[6], 40.0, "and the last five");
        assert_eq!(smooth5(&[1.0, 3.0]), vec![2.0, 2.0]);
    }
}
