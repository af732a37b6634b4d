//! How much memory a configuration needs, estimated before anything is allocated, so that a
//! configuration the machine cannot hold is a named error instead of a learner that grows until
//! the kernel kills it (issue 15).
//!
//! The estimate follows the networks of `mahppo::network` and the learner's update buffer
//! layer by layer; its factors are upper bounds of how many copies exist at once (they were
//! checked against the peak RSS of real runs, see [`MemoryEstimate`]). It is meant to catch
//! configurations that are off by orders of magnitude, not to budget the last megabyte.

use crate::{Algo, LogStd, MahppoConfig, Network};

/// The dimensions of the scenario the networks see.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NetworkShape {
    /// D, observation length.
    pub observation_len: usize,
    /// M, UAVs (agents).
    pub num_uavs: usize,
    /// N, subcarriers per UAV.
    pub num_subcarriers: usize,
    /// K, ground users (the assignment has K + 1 options).
    pub num_users: usize,
    /// Bytes one stored transition takes in the learner's buffer (observation, actions,
    /// log-probs, mask, reward, done, as they arrive in fragments).
    pub transition_bytes: usize,
    /// Values of an observation the update rebuilds beyond what a transition stores (the
    /// observation extras' M·K distances, `trajectory::distances`; 0 without the extras).
    pub rebuilt_values: usize,
}

/// Bytes per f32.
const F32: f64 = 4.0;
/// Copies of every parameter the learner holds: weights, gradient, Adam's two moments, the
/// weights message, the checkpoint being written, and one spare.
const PARAMETER_COPIES: f64 = 7.0;
/// Copies of the buffer during an update: the fragments as received, the update's tensors
/// (observations, actions, old log-probs, values, advantages, returns) and a minibatch gather.
const BUFFER_COPIES: f64 = 3.0;
/// Copies of the rebuilt distances during an update: the whole observations and a minibatch
/// gather.
const REBUILT_COPIES: f64 = 2.0;
/// Activations kept per unit and sample in a minibatch's forward and backward pass
/// (pre-activation, activation, their gradients).
const ACTIVATION_COPIES: f64 = 4.0;
/// The learner process's fixed cost (libtorch, the runtime, allocator slack): the paper's run
/// peaks at 159 MiB in all.
const BASE_BYTES: f64 = 150.0 * 1024.0 * 1024.0;

/// Estimated peak memory of a learner, by part (bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryEstimate {
    /// Parameters of actors and critic (f32 count).
    pub parameters: f64,
    /// Parameters with their gradients, optimiser state and copies.
    pub parameter_bytes: f64,
    /// The update buffer of M̄ transitions, its tensors, and the activations of the
    /// no-gradient pass over the whole buffer (the critic's values).
    pub buffer_bytes: f64,
    /// Activations of a minibatch's forward and backward pass.
    pub activation_bytes: f64,
}

impl MemoryEstimate {
    /// The whole estimate, fixed cost included.
    pub fn total_bytes(&self) -> f64 {
        self.parameter_bytes + self.buffer_bytes + self.activation_bytes + BASE_BYTES
    }

    /// The field to change when the estimate is too large: the one behind its largest part.
    pub fn dominant_field(&self, config: &MahppoConfig) -> &'static str {
        let parts = [
            (self.parameter_bytes, "network widths"),
            (self.buffer_bytes, "buffer_size"),
            (self.activation_bytes, "minibatch_size"),
        ];
        let (_, field) = parts
            .into_iter()
            .fold((f64::MIN, ""), |a, b| if b.0 > a.0 { b } else { a });
        if field == "network widths" {
            // The widest of the three width settings.
            let trunk = config.actor_trunk.iter().copied().max().unwrap_or(0);
            let critic = config.critic_hidden.iter().copied().max().unwrap_or(0);
            if config.branch_width * 5 >= trunk.max(critic) {
                "branch_width"
            } else if trunk >= critic {
                "actor_trunk"
            } else {
                "critic_hidden"
            }
        } else {
            field
        }
    }
}

/// Units and weights of a stack of linear layers `input → widths…` (per sample: the sum of
/// the widths; weights: Σ in·out + out).
fn mlp(input: f64, widths: &[f64]) -> (f64, f64) {
    let mut inp = input;
    let (mut units, mut weights) = (0.0, 0.0);
    for &w in widths {
        units += w;
        weights += inp * w + w;
        inp = w;
    }
    (units, weights)
}

/// The estimate for `config` on `shape` (f64 throughout: absurd values do not overflow).
pub fn estimate(config: &MahppoConfig, shape: &NetworkShape) -> MemoryEstimate {
    if config.network == Network::Entity {
        return estimate_entity(config, shape);
    }
    let m = shape.num_uavs as f64;
    let n = shape.num_subcarriers as f64;
    let options = shape.num_users as f64 + 1.0;
    let d = shape.observation_len as f64;
    let (groups, agents) = match config.algo {
        Algo::Mahppo | Algo::Exploration => (m, 1.0),
        Algo::Hppo => (1.0, m),
    };
    let trunk: Vec<f64> = config.actor_trunk.iter().map(|&w| w as f64).collect();
    let t = trunk.last().copied().unwrap_or(0.0);
    let width = config.branch_width as f64;
    // Trunk, the five branches as one layer, the five heads (SPEC §7's action layout).
    let (trunk_units, trunk_weights) = mlp(d, &trunk);
    let (branch_units, branch_weights) = mlp(t, &[5.0 * width]);
    let head_outputs = agents * (n * options + (n + 1.0) + 3.0);
    let mut head_weights = width * head_outputs + head_outputs;
    if config.log_std == LogStd::StateDependent {
        let gaussian = agents * (n + 1.0 + 3.0);
        head_weights += width * gaussian + gaussian;
    }
    let actor_units = groups * (trunk_units + branch_units + head_outputs);
    let actor_weights = groups * (trunk_weights + branch_weights + head_weights);
    let critic: Vec<f64> = config.critic_hidden.iter().map(|&w| w as f64).collect();
    let (critic_units, critic_weights) = mlp(d, &critic);
    let critic_weights = critic_weights + critic.last().copied().unwrap_or(0.0) + 1.0;
    let parameters = actor_weights + critic_weights;
    let units = actor_units + critic_units + 1.0;
    let buffer = config.buffer_size as f64;
    let minibatch = (config.minibatch_size as f64).min(buffer);
    // The critic's no-gradient pass over the whole buffer keeps about two layers alive.
    let widest = critic.iter().copied().fold(1.0, f64::max);
    MemoryEstimate {
        parameters,
        parameter_bytes: parameters * F32 * PARAMETER_COPIES,
        buffer_bytes: buffer * shape.transition_bytes as f64 * BUFFER_COPIES
            + buffer * shape.rebuilt_values as f64 * F32 * REBUILT_COPIES
            + buffer * widest * F32 * 2.0,
        activation_bytes: minibatch * units * F32 * ACTIVATION_COPIES,
    }
}

/// [`estimate`] for `network = "entity"` (`mahppo::entity`): a fixed number of weights, and
/// activations per UAV, per pair of UAVs and per (UAV, GU) pair.
fn estimate_entity(config: &MahppoConfig, shape: &NetworkShape) -> MemoryEstimate {
    let (m, n, k) = (
        shape.num_uavs as f64,
        shape.num_subcarriers as f64,
        shape.num_users as f64,
    );
    let d = config.branch_width as f64;
    let paper_len = 2 * shape.num_users + 6 * shape.num_uavs + 1;
    let gu_features = if shape.observation_len > paper_len {
        6.0
    } else {
        4.0
    };
    let c = n + 1.0 + 3.0;
    // One encoder: own (7), other UAVs (6) and GUs embedded to d, the attention query, then
    // the trunk on their three d-wide parts; its units per observation and its weights.
    let encoder = |widths: &[i64]| {
        let widths: Vec<f64> = widths.iter().map(|&w| w as f64).collect();
        let (trunk_units, trunk_weights) = mlp(3.0 * d, &widths);
        let weights = (7.0 + 6.0 + gu_features + d + 4.0) * d + trunk_weights;
        let units = m * (2.0 * d + (m - 1.0).max(0.0) * d + k * (d + 1.0) + trunk_units);
        (units, weights, widths.last().copied().unwrap_or(0.0))
    };
    let (actor_units, actor_weights, t) = encoder(&config.actor_trunk);
    let head_weights = t * (c + n * d + n) + (c + n * d + n) + d * d + d + c;
    let head_units = m * (n * d + k * d + n * (k + 1.0) + c);
    let (critic_units, critic_weights, w) = encoder(&config.critic_hidden);
    let parameters = actor_weights + head_weights + critic_weights + w + 1.0;
    let units = actor_units + head_units + critic_units + 1.0;
    let buffer = config.buffer_size as f64;
    let minibatch = (config.minibatch_size as f64).min(buffer);
    MemoryEstimate {
        parameters,
        parameter_bytes: parameters * F32 * PARAMETER_COPIES,
        // The critic's no-gradient pass over the whole buffer keeps about two layers of
        // (UAV, GU) pairs alive.
        buffer_bytes: buffer * shape.transition_bytes as f64 * BUFFER_COPIES
            + buffer * shape.rebuilt_values as f64 * F32 * REBUILT_COPIES
            + buffer * m * k * d * F32 * 2.0,
        activation_bytes: minibatch * units * F32 * ACTIVATION_COPIES,
    }
}

/// The memory this process may use (bytes): the machine's `MemTotal`, or its cgroup's
/// `memory.max` when that is lower; `None` where neither can be read (then nothing is refused).
pub fn memory_limit_bytes() -> Option<f64> {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix("MemTotal:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
                .map(|kib| kib * 1024.0)
        });
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok());
    match (total, cgroup) {
        (Some(t), Some(c)) => Some(t.min(c)),
        (t, c) => t.or(c),
    }
}

/// Gibibytes, for messages.
pub fn gib(bytes: f64) -> f64 {
    bytes / (1024.0 * 1024.0 * 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's scenario: M = 3, N = 2, K = 6, D = 2K + 6M + 1 = 31.
    const PAPER: NetworkShape = NetworkShape {
        observation_len: 31,
        num_uavs: 3,
        num_subcarriers: 2,
        num_users: 6,
        transition_bytes: 340,
        rebuilt_values: 0,
    };

    #[test]
    fn parameters_are_counted_layer_by_layer() {
        let c = MahppoConfig {
            actor_trunk: vec![4],
            critic_hidden: vec![5],
            branch_width: 2,
            log_std: LogStd::StateIndependent,
            algo: Algo::Mahppo,
            ..MahppoConfig::default()
        };
        let e = estimate(&c, &PAPER);
        // Per UAV: trunk 31·4 + 4 = 128; branches 4·10 + 10 = 50; heads with 2·7 + 3 + 3 = 20
        // outputs: 2·20 + 20 = 60 → 238, times 3 UAVs = 714. Critic: 31·5 + 5 + 5 + 1 = 166.
        assert_eq!(e.parameters, 714.0 + 166.0);
        // HPPO: one actor whose heads output all three UAVs' actions (60 outputs).
        let h = estimate(
            &MahppoConfig {
                algo: Algo::Hppo,
                ..c.clone()
            },
            &PAPER,
        );
        assert_eq!(h.parameters, 128.0 + 50.0 + (2.0 * 60.0 + 60.0) + 166.0);
    }

    #[test]
    fn the_default_fits_in_a_small_machine_and_absurd_values_do_not() {
        let paper = estimate(&MahppoConfig::default(), &PAPER);
        assert!(gib(paper.total_bytes()) < 1.0, "{paper:?}");
        let huge_buffer = MahppoConfig {
            buffer_size: 100_000_000_000,
            ..MahppoConfig::default()
        };
        let e = estimate(&huge_buffer, &PAPER);
        assert!(gib(e.total_bytes()) > 1e4);
        assert_eq!(e.dominant_field(&huge_buffer), "buffer_size");
        let wide = MahppoConfig {
            actor_trunk: vec![100_000; 3],
            ..MahppoConfig::default()
        };
        assert_eq!(estimate(&wide, &PAPER).dominant_field(&wide), "actor_trunk");
    }
}
