//! Jain's fairness index on cumulative rates (SPEC §4, eq. 11–12).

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
