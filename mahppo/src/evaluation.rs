//! A learned policy's deterministic evaluation on whole episodes, every episode stepped in
//! lockstep so that one forward pass acts for all of them: the learner's evaluation during
//! training (`run.eval_every_updates`), 64 episodes in about 60 forward passes.
//!
//! Episode i is reset with `episode_seed(seed, stream, i)`, as in
//! [`swarm_env::evaluate`]; the learner uses [`swarm_env::TRAINING_EVALUATION_STREAM`], which
//! neither training shards nor the `eval` binary use. Each action is the mode of the policy
//! (deterministic), so the agent's state and every random stream of training are untouched.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::evaluate::EvaluateError;
use swarm_env::{episode_seed, EpisodeMetrics, SwarmEnv};

use crate::ppo::Agent;

/// Plays `episodes` episodes of `config`'s scenario with `agent`'s mode and returns each
/// episode's metrics, in order.
pub fn evaluate(
    agent: &Agent,
    config: &swarm_env::Config,
    episodes: usize,
    seed: u64,
    stream: u64,
) -> Result<Vec<EpisodeMetrics>, EvaluateError> {
    if episodes == 0 {
        return Err(EvaluateError::NoEpisodes);
    }
    let mut envs = (0..episodes)
        .map(|_| SwarmEnv::new(config.clone()))
        .collect::<Result<Vec<_>, _>>()?;
    let d = envs[0].observation().len();
    let mut observations = Vec::with_capacity(episodes * d);
    for (i, env) in envs.iter_mut().enumerate() {
        observations.extend_from_slice(env.reset(episode_seed(seed, stream, i as u64)));
    }
    // The mode draws nothing; the generator only satisfies the signature.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
    for slot in 1..=config.slots_per_episode {
        let sampled = agent.act(&observations, true, &mut rng);
        for (i, (env, action)) in envs.iter_mut().zip(&sampled.actions).enumerate() {
            let t = env.step(action).map_err(|source| EvaluateError::Step {
                policy: agent.config().algo.name().to_string(),
                episode: i,
                slot,
                source,
            })?;
            observations[i * d..(i + 1) * d].copy_from_slice(t.observation);
        }
    }
    Ok(envs.iter().map(SwarmEnv::episode_metrics).collect())
}
