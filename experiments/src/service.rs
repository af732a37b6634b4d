//! Who serves whom, from how far: the geometry of a policy's assignments, per episode.
//!
//! The study (issue 12) found the learned swarm's sum rate about 20% below heuristic-loiter's
//! with no idle draws to blame. These metrics separate the two remaining causes: *which* GU a
//! subcarrier serves (a GU served by a farther UAV than its nearest costs path loss and adds
//! interference) and *where* the UAVs fly (how far the nearest UAV is from each GU).

use swarm_env::{JointAction, SwarmEnv};

/// Names of [`ServiceGeometry::values`], in order.
pub const NAMES: [&str; 3] = [
    "served_by_nearest_uav",
    "served_distance_m",
    "gu_nearest_uav_distance_m",
];

/// Sums over one episode's slots.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ServiceGeometry {
    served: u64,
    by_nearest: u64,
    served_distance_m: f64,
    gu_slots: u64,
    nearest_distance_m: f64,
}

impl ServiceGeometry {
    /// Adds the slot `env` has just scored, whose action was `action` (the positions are the
    /// slot's, where SPEC §6 computes its channel). Horizontal distances.
    pub fn record(&mut self, action: &JointAction, env: &SwarmEnv) {
        let uavs = env.uav_positions_m();
        let users = env.user_positions_m();
        let distance_m = |m: usize, k: usize| {
            let (q, u) = (&uavs[m], users[k]);
            ((q.x - u[0]).powi(2) + (q.y - u[1]).powi(2)).sqrt()
        };
        let nearest = |k: usize| {
            (0..uavs.len())
                .map(|m| (m, distance_m(m, k)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("M ≥ 1")
        };
        for k in 0..users.len() {
            self.gu_slots += 1;
            self.nearest_distance_m += nearest(k).1;
        }
        for (m, uav) in action.uavs.iter().enumerate() {
            for &k in uav.assignment.iter().flatten() {
                self.served += 1;
                self.served_distance_m += distance_m(m, k);
                // Ties (two UAVs exactly as near) count as nearest.
                if distance_m(m, k) <= nearest(k).1 {
                    self.by_nearest += 1;
                }
            }
        }
    }

    /// [`NAMES`]' values: the share of served (GU, slot) pairs whose UAV is the GU's nearest,
    /// the mean serving distance, and the mean distance from a GU to its nearest UAV (m). A
    /// share or mean over nothing is 0.
    pub fn values(&self) -> [f64; 3] {
        let per = |sum: f64, n: u64| if n == 0 { 0.0 } else { sum / n as f64 };
        [
            per(self.by_nearest as f64, self.served),
            per(self.served_distance_m, self.served),
            per(self.nearest_distance_m, self.gu_slots),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::ServiceGeometry;
    use swarm_env::{Config, JointAction, SwarmEnv};

    #[test]
    fn the_nearest_share_and_the_distances_by_hand() {
        // Two UAVs held at their starting points, two GUs wherever the episode put them; GU k
        // on subcarrier k of the UAV given.
        let mut config = Config::with_counts(2, 2, 2);
        config.uav_initial_positions_m = vec![[100.0, 100.0, 60.0], [400.0, 100.0, 60.0]];
        let mut env = SwarmEnv::new(config.clone()).unwrap();
        env.reset(3);
        let mut hold = JointAction::idle(&config);
        hold.uavs.iter_mut().for_each(|u| u.speed_mps = 0.0);
        env.step(&hold).unwrap();
        let users = env.user_positions_m().to_vec();
        let uavs = [[100.0, 100.0], [400.0, 100.0]];
        let d = |m: usize, k: usize| {
            let (q, u): ([f64; 2], [f64; 2]) = (uavs[m], users[k]);
            ((q[0] - u[0]).powi(2) + (q[1] - u[1]).powi(2)).sqrt()
        };
        let near = |k: usize| usize::from(d(1, k) < d(0, k));
        let serve = |uav_of: [usize; 2]| {
            let mut a = JointAction::idle(&config);
            for (k, &m) in uav_of.iter().enumerate() {
                a.uavs[m].assignment[k] = Some(k);
            }
            a
        };
        let coverage = (d(near(0), 0) + d(near(1), 1)) / 2.0;
        for (uav_of, share) in [([near(0), near(1)], 1.0), ([1 - near(0), 1 - near(1)], 0.0)] {
            let mut g = ServiceGeometry::default();
            g.record(&serve(uav_of), &env);
            let [s, served_m, nearest_m] = g.values();
            assert_eq!(s, share, "{uav_of:?}");
            assert!((served_m - (d(uav_of[0], 0) + d(uav_of[1], 1)) / 2.0).abs() < 1e-9);
            assert!((nearest_m - coverage).abs() < 1e-9);
        }
        // Nothing served: the share and the serving distance are 0, the coverage is not.
        let mut idle = ServiceGeometry::default();
        idle.record(&JointAction::idle(&config), &env);
        assert_eq!(idle.values()[..2], [0.0, 0.0]);
        assert!((idle.values()[2] - coverage).abs() < 1e-9);
    }
}
