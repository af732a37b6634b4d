//! An episode's metrics as two fixed lists (what a fragment carries) and back.

use swarm_env::{EpisodeMetrics, Interventions};

#[test]
fn reals_and_counts_round_trip_every_field() {
    let m = EpisodeMetrics {
        slots: 60,
        episode_return: 1.5,
        final_fairness: 0.75,
        mean_fairness: 0.5,
        energy_kj: 8.25,
        sum_rate: 2600.0,
        energy_efficiency: 0.25,
        interventions: Interventions {
            speed_clipped: 1,
            accel_clipped: 2,
            box_clipped: 3,
            separation_halved: 4,
            separation_stopped: 5,
        },
        mean_altitude_m: 80.0,
        mean_speed_mps: 9.5,
        idle_fraction: 0.125,
        unserved_users: 6,
    };
    assert_eq!(m.counts(), [1, 2, 3, 4, 5, 6]);
    assert_eq!(m.reals()[0], 1.5);
    assert_eq!(m.reals()[8], 0.125);
    assert_eq!(EpisodeMetrics::from_parts(60, m.reals(), m.counts()), m);
}
