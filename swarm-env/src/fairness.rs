//! Jain's fairness index on cumulative rates (SPEC §4, eq. 11–12), and the fairness carried
//! across evaluation episodes that the paper's 0.98–0.99 can be compared with (SPEC §8).

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

/// When the cumulative rates R̄_k behind the reward's fairness start again from zero (SPEC §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FairnessReset {
    /// At every reset, as eq. 9–12 say (SPEC §4): the default.
    #[default]
    Episode,
    /// Never: R̄_k and R̄ carry across an env's episodes, as the paper's code probably did
    /// (SPEC §8). Only the reward's f̂ and the observation see the carried sums; the episode's
    /// metrics stay per episode.
    Never,
}

impl FairnessReset {
    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Episode => "episode",
            Self::Never => "never",
        }
    }
}

/// Jain's index (Σx)² / (K Σx²) of non-negative values; 0 when they are all zero.
///
/// The rate ratios f_k = R̄_k / R̄ of eq. 11 only rescale the values, which Jain's index ignores;
/// the values are scaled by their maximum here instead, so tiny rates cannot underflow.
pub fn jain_index(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(0.0_f64, f64::max);
    if values.is_empty() || max <= 0.0 {
        return 0.0;
    }
    let inv_max = 1.0 / max;
    let (mut sum, mut sum_sq) = (0.0, 0.0);
    for &x in values {
        let x = x * inv_max;
        sum += x;
        sum_sq += x * x;
    }
    // Cauchy–Schwarz bounds it by 1; rounding can exceed that by an ulp.
    (sum * sum / (values.len() as f64 * sum_sq)).min(1.0)
}

/// `fairness_carried` (SPEC §8): Jain's index over every GU's cumulative rate summed over the
/// episodes, GU index k of every episode pooled — the fairness an evaluation would report if
/// R̄_k were never reset between its consecutive episodes. `final_rates[e]` is episode e's
/// R̄_k(T), one value per GU; 0 without episodes.
pub fn carried_fairness(final_rates: &[Vec<f64>]) -> f64 {
    let Some(first) = final_rates.first() else {
        return 0.0;
    };
    let mut totals = vec![0.0; first.len()];
    for rates in final_rates {
        for (total, r) in totals.iter_mut().zip(rates) {
            *total += r;
        }
    }
    jain_index(&totals)
}

/// [`carried_fairness`] with a 95% interval from a bootstrap over episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CarriedFairness {
    /// The carried fairness of the episodes as they are.
    pub value: f64,
    /// `value` − 1.96 · `std_error`.
    pub ci95_low: f64,
    /// `value` + 1.96 · `std_error`, at most 1 (Jain's index cannot exceed it).
    pub ci95_high: f64,
    /// The standard deviation of the bootstrap replicates.
    pub std_error: f64,
    /// Replicates drawn (each n episodes drawn with replacement from the n).
    pub resamples: usize,
}

/// Bootstrap replicates [`CarriedFairness`] draws.
pub const CARRIED_FAIRNESS_RESAMPLES: usize = 1000;

/// [`carried_fairness`] of `final_rates` and its 95% interval: ± 1.96 standard errors, the
/// standard error being the spread of `resamples` bootstrap replicates of the episodes drawn
/// from `seed` (the same arguments always give the same interval). Episodes are resampled
/// whole: the GUs of one episode are not independent draws.
///
/// Not the replicates' percentiles: the carried fairness sits at Jain's maximum (GU identities
/// are exchangeable, so it tends to 1 as episodes are added), and a replicate, which repeats
/// some episodes, evens the GUs out less than the n distinct episodes do; its percentiles lie
/// below the value and may not contain it. Compare carried fairness only at equal numbers of
/// episodes (the paper's 100).
pub fn carried_fairness_with_ci(
    final_rates: &[Vec<f64>],
    resamples: usize,
    seed: u64,
) -> CarriedFairness {
    let value = carried_fairness(final_rates);
    let n = final_rates.len();
    let std_error = if n == 0 || resamples < 2 {
        0.0
    } else {
        let k = final_rates[0].len();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut totals = vec![0.0; k];
        let replicates: Vec<f64> = (0..resamples)
            .map(|_| {
                totals.fill(0.0);
                for _ in 0..n {
                    let rates = &final_rates[rng.random_range(0..n)];
                    for (total, r) in totals.iter_mut().zip(rates) {
                        *total += r;
                    }
                }
                jain_index(&totals)
            })
            .collect();
        let mean = replicates.iter().sum::<f64>() / resamples as f64;
        let var =
            replicates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (resamples - 1) as f64;
        var.sqrt()
    };
    CarriedFairness {
        value,
        ci95_low: (value - 1.96 * std_error).max(0.0),
        ci95_high: (value + 1.96 * std_error).min(1.0),
        std_error,
        resamples: if n == 0 { 0 } else { resamples },
    }
}
