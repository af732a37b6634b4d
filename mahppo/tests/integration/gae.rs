//! GAE (SPEC §7, eq. 35) against values computed by hand: two envs, a done inside one
//! segment, and a bootstrap at a segment cut.

use mahppo::config::{CriticTarget, MahppoConfig};
use mahppo::ppo::{advantages, Rollout};
use mahppo::Dims;
use trajectory::{Observations, Transitions};

const DIMS: Dims = Dims {
    num_uavs: 1,
    num_subcarriers: 1,
    num_users: 2,
    observation_len: 1,
};

/// A segment of `rewards.len()` steps; only rewards, dones and the bootstrap matter to GAE.
fn push(rollout: &mut Rollout, rewards: &[f32], dones: &[u8], bootstrap_obs: f32) {
    let steps = rewards.len();
    let t = Transitions {
        observations: Observations::zeros(steps),
        positions: vec![],
        assignments: vec![2; steps],
        continuous: vec![0.0; steps * DIMS.continuous_len()],
        log_probs: vec![0.0; steps],
        start_masks: vec![0; steps],
        rewards: rewards.to_vec(),
        dones: dones.to_vec(),
    };
    t.check(&DIMS, steps).unwrap();
    rollout.push_segment(&t, steps, &[bootstrap_obs], &[]);
}

fn close(got: &[f64], expected: &[f64]) -> bool {
    got.len() == expected.len() && got.iter().zip(expected).all(|(g, e)| (g - e).abs() < 1e-12)
}

#[test]
fn gae_by_hand_across_a_done_and_a_segment_cut() {
    let mut rollout = Rollout::new(DIMS);
    // Env 0: three steps, its episode ends after the second (done), a new one starts.
    push(&mut rollout, &[1.0, 2.0, 3.0], &[0, 1, 0], 0.0);
    // Env 1: two steps cut by the buffer (no done): bootstrapped from the next observation.
    push(&mut rollout, &[1.0, 1.0], &[0, 0], 0.0);
    let values = [0.5, 1.0, 2.0, 1.0, 1.0];
    let bootstrap_values = [4.0, 2.0];
    let mut config = MahppoConfig {
        gamma: 0.5,
        gae_lambda: 0.5,
        ..MahppoConfig::default()
    };
    // δ_t = r_t + γ V(s_{t+1}) (1 − d_t) − V(s_t); A_t = δ_t + γλ (1 − d_t) A_{t+1}, γλ = 0.25.
    // Env 0, t = 2: δ = 3 + 0.5·4 − 2 = 3, A = 3.
    //        t = 1: done, δ = 2 − 1 = 1, A = 1 (nothing flows back across the done).
    //        t = 0: δ = 1 + 0.5·1 − 0.5 = 1, A = 1 + 0.25·1 = 1.25.
    // Env 1, t = 1: δ = 1 + 0.5·2 − 1 = 1, A = 1 (env 1's own bootstrap, not env 0's).
    //        t = 0: δ = 1 + 0.5·1 − 1 = 0.5, A = 0.5 + 0.25·1 = 0.75.
    let (adv, targets) = advantages(&rollout, &values, &bootstrap_values, &config);
    assert!(close(&adv, &[1.25, 1.0, 3.0, 0.75, 1.0]), "{adv:?}");
    // GAE targets: A + V.
    assert!(close(&targets, &[1.75, 2.0, 5.0, 1.75, 2.0]), "{targets:?}");

    // Monte-Carlo targets: G_t = r_t + γ (1 − d_t) G_{t+1}, G_T = V(bootstrap).
    // Env 0: G_2 = 3 + 0.5·4 = 5, G_1 = 2 (done), G_0 = 1 + 0.5·2 = 2.
    // Env 1: G_1 = 1 + 0.5·2 = 2, G_0 = 1 + 0.5·2 = 2.
    config.critic_target = CriticTarget::MonteCarlo;
    let (adv_mc, targets_mc) = advantages(&rollout, &values, &bootstrap_values, &config);
    assert_eq!(adv_mc, adv, "the critic target does not change advantages");
    assert!(
        close(&targets_mc, &[2.0, 2.0, 5.0, 2.0, 2.0]),
        "{targets_mc:?}"
    );
}
