//! SINR and achievable rate with co-channel interference (SPEC §4, eq. 6–8).
//!
//! All UAVs share the same N subcarriers; a GU served by UAV m on subcarrier n hears every other
//! UAV that transmits on n as interference. Within one UAV the subcarriers are orthogonal.

/// The shape of a slot's allocation: M UAVs, N subcarriers each, K GUs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation<'a> {
    /// Row-major M × N: the GU served by UAV m on subcarrier n, `None` = idle.
    pub assignment: &'a [Option<usize>],
    /// Row-major M × N transmit powers p_{m,n} (W); an idle subcarrier transmits nothing
    /// whatever its entry says.
    pub power_w: &'a [f64],
    /// N.
    pub num_subcarriers: usize,
}

/// SINR γ_{k,m,n} of the GU on (m, n) (eq. 6). `gains` is row-major M × K (G_k^m, linear).
#[inline]
pub fn sinr(
    allocation: &Allocation<'_>,
    gains: &[f64],
    num_users: usize,
    noise_w: f64,
    uav: usize,
    subcarrier: usize,
) -> Option<f64> {
    let n_sub = allocation.num_subcarriers;
    let user = allocation.assignment[uav * n_sub + subcarrier]?;
    let num_uavs = allocation.assignment.len() / n_sub;
    let mut interference_w = 0.0;
    for j in (0..num_uavs).filter(|&j| j != uav) {
        let i = j * n_sub + subcarrier;
        if allocation.assignment[i].is_some() {
            interference_w += allocation.power_w[i] * gains[j * num_users + user];
        }
    }
    let signal_w = allocation.power_w[uav * n_sub + subcarrier] * gains[uav * num_users + user];
    Some(signal_w / (interference_w + noise_w))
}

/// Rate of every GU in this slot, R_k = Σ φ log2(1 + γ) (eq. 7, bit/s/Hz), written to
/// `rates_out` (length K); returns the sum rate R_c (eq. 8).
pub fn user_rates(
    allocation: &Allocation<'_>,
    gains: &[f64],
    noise_w: f64,
    rates_out: &mut [f64],
) -> f64 {
    let num_users = rates_out.len();
    let n_sub = allocation.num_subcarriers;
    let num_uavs = allocation.assignment.len() / n_sub;
    rates_out.fill(0.0);
    let mut sum_rate = 0.0;
    for m in 0..num_uavs {
        for n in 0..n_sub {
            if let Some(gamma) = sinr(allocation, gains, num_users, noise_w, m, n) {
                let user = allocation.assignment[m * n_sub + n].expect("sinr implies served");
                let rate = gamma.log2_1p();
                rates_out[user] += rate;
                sum_rate += rate;
            }
        }
    }
    sum_rate
}

/// log2(1 + x) accurate for small x.
trait Log2OnePlus {
    fn log2_1p(self) -> f64;
}

impl Log2OnePlus for f64 {
    #[inline]
    fn log2_1p(self) -> f64 {
        self.ln_1p() * std::f64::consts::LOG2_E
    }
}
