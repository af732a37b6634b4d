//! The swarmrl learner: gathers trajectory fragments from the actors, runs the MAHPPO-AM
//! update (Algorithm 1) on every M̄ transitions, broadcasts the new weights, checkpoints and
//! writes the run's metrics. Evaluation and reports live in the `experiments` crate.
//!
//! # Synchronous rounds (default, as the paper)
//! For policy version v the learner publishes the weights with a collection order of
//! S = ⌈missing / ΣE⌉ steps per env, ΣE the envs of the alive actors. Each actor steps exactly
//! S slots with v and waits, so every transition of update v comes from v. If actors die, the
//! learner republishes the same parameters as version v+1 with an order for what is still
//! missing (data of v and v+1 are from identical parameters). The buffer is cut to exactly M̄
//! in (actor, sequence) order, so it does not depend on scheduling (see [`gather`]).
//!
//! # Asynchronous rounds (`max_policy_lag` L > 0)
//! Actors keep stepping (order 0); fragments up to L versions old are used (their stored
//! behaviour log-probs keep the ratio right), older ones are dropped and counted.
#![deny(missing_docs)]

pub mod cli;
pub mod gather;
pub mod inbox;
pub mod membership;
pub mod output;
pub mod ownership;
pub mod port;
pub mod shards;
pub mod tensorboard;
pub mod train;

use std::path::PathBuf;

/// Every allocation of a process that links the learner, libtorch's too (mimalloc's
/// `override` replaces `malloc` and `free` for the whole process), comes from mimalloc.
///
/// An update allocates and frees the same tensors every minibatch step; for the entity
/// network at scale they are hundreds of megabytes (its GU embeddings are B · M · K · d floats).
/// glibc's malloc maps every block over its mmap threshold (at most 32 MiB; in a thread's own
/// arena, as the update's is, every block over 64 MiB) and unmaps it on `free`, so each step
/// paid for fresh zeroed pages from the kernel; serving them from glibc's heap instead fragmented
/// it until fast.toml's update at m64 ran out of 24 GiB. mimalloc reuses
/// freed blocks and returns them to the system soon after. Measured in
/// docs/results/scale.md.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// How long mimalloc keeps freed memory before returning it to the system (ms): 1000,
/// mimalloc's own default, set explicitly so that the bench (which does not set it) measures
/// the learner's allocator. Since the update runs in micro-batches at scale
/// (`mahppo.micro_batch_pairs`) it allocates and frees the same slices' tensors again and
/// again, and memory given back too soon is faulted in and zeroed by the kernel anew: at m64
/// under entity.toml the updates took 84–90 s at 100 ms (the setting before, chosen for memory
/// when one pass held 7 GiB), 64–67 s at 1000, 62–66 s at 10,000 and 54–63 s in two runs never
/// purging (the largest process 1.0, 1.03, 1.01 and 1.12–1.22 GiB); the last three differ by
/// this machine's run-to-run spread, so the default wins on bounded memory. At the paper's size
/// no difference (docs/results/scale/purge-delay.json, `after_micro_batches`).
pub const ALLOCATOR_PURGE_DELAY_MS: i64 = 1000;

/// mimalloc.h's `mi_option_purge_delay` (v3; libmimalloc-sys does not export it).
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

/// Sets mimalloc's options for the learner's processes ([`ALLOCATOR_PURGE_DELAY_MS`]), unless
/// the environment sets them (`MIMALLOC_PURGE_DELAY`, mimalloc's own variable, wins).
pub fn configure_allocator() {
    extern "C" {
        fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
    }
    if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
        // SAFETY: sets one option of the allocator this crate links; `cli::main` calls this
        // first, before the learner starts a thread.
        unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, ALLOCATOR_PURGE_DELAY_MS as _) };
    }
}

pub use train::{train, Exit, Fault, TrainOptions, TrainSummary, UpdateRecord};

/// The learner cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// The run configuration cannot be used.
    #[error(transparent)]
    RunConfig(#[from] run_config::RunConfigError),
    /// The networks cannot be built from the hyperparameters.
    #[error("networks: {0}")]
    Networks(#[from] mahppo::config::MahppoConfigError),
    /// A fresh run was asked for in a directory that already holds one.
    #[error("{dir} already holds a run")]
    RunExists {
        /// The run directory.
        dir: PathBuf,
    },
    /// Another learner process owns the run directory.
    #[error("{dir} is in use by another learner (pid {}); stop it first, or choose another --out", owner.map_or("unknown".to_string(), |p| p.to_string()))]
    RunLocked {
        /// The run directory.
        dir: PathBuf,
        /// The owner's pid, as its lock file says.
        owner: Option<u32>,
    },
    /// Another learner is running on the transport service.
    #[error("another learner (pid {}) is running on service {service}; stop it, or give this run another --service", owner.map_or("unknown".to_string(), |p| p.to_string()))]
    ServiceInUse {
        /// The service prefix.
        service: String,
        /// The other learner's pid.
        owner: Option<u32>,
    },
    /// A file of the run directory could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The TensorBoard event file could not be written (`--no-tensorboard` turns it off).
    #[error(transparent)]
    Tensorboard(#[from] tensorboard::TensorboardError),
    /// The run cannot be resumed from there.
    #[error("cannot resume from {path}: {message}")]
    Resume {
        /// The checkpoint or run directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Writing or reading a checkpoint failed.
    #[error(transparent)]
    Checkpoint(#[from] mahppo::checkpoint::CheckpointError),
    /// The reference policy of `mahppo.imitation` could not be recorded.
    #[error(transparent)]
    Imitation(#[from] mahppo::imitation::ImitationError),
    /// The evaluation during training failed (`run.eval_every_updates`).
    #[error("evaluation during training: {0}")]
    Evaluation(#[source] swarm_env::evaluate::EvaluateError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] protocol::transport::TransportError),
    /// A failure injected by a test (`TrainOptions::fault`).
    #[error("injected failure after update {update}")]
    Injected {
        /// The update after which it failed.
        update: u64,
    },
    /// No actor was alive for too long; a checkpoint was written.
    #[error("no actor alive for {waited_s:.0} s; checkpoint written to {checkpoint}")]
    NoActors {
        /// How long.
        waited_s: f64,
        /// The checkpoint written.
        checkpoint: PathBuf,
        /// The service prefix actors must use.
        service: String,
        /// The run's config file.
        config: PathBuf,
    },
}

#[cfg(test)]
mod allocator_tests {
    use std::ffi::c_void;

    extern "C" {
        // mimalloc's: whether `p` is in memory it manages.
        fn mi_is_in_heap_region(p: *const c_void) -> bool;
        fn mi_option_get(option: std::ffi::c_int) -> std::ffi::c_long;
        fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
    }

    #[test]
    fn the_purge_delay_is_the_learners_unless_the_environment_sets_it() {
        // The index is mimalloc.h's; a wrong one would read (and set) another option.
        // SAFETY: reads one option.
        let set = std::env::var("MIMALLOC_PURGE_DELAY").ok();
        let before = unsafe { mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        if set.is_none() {
            assert_eq!(
                before, 1000,
                "mimalloc v3's default purge delay (ms): the option's index is right"
            );
        }
        if set.is_none() {
            // The learner's value is mimalloc's default: set another first, so that the check
            // below sees configure_allocator set it.
            // SAFETY: sets one option; this test alone touches it.
            unsafe { mi_option_set(super::MI_OPTION_PURGE_DELAY, 7) };
        }
        super::configure_allocator();
        let after = unsafe { mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        let expected = set.map_or(super::ALLOCATOR_PURGE_DELAY_MS as std::ffi::c_long, |v| {
            v.parse().unwrap()
        });
        assert_eq!(after, expected);
    }

    fn minor_faults_of_this_thread() -> i64 {
        // SAFETY: getrusage writes only the struct it is given.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        assert_eq!(
            unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) },
            0
        );
        usage.ru_minflt
    }

    #[test]
    fn libtorch_and_malloc_allocate_from_mimalloc() {
        let tensor = tch::Tensor::zeros([1 << 20], (tch::Kind::Float, tch::Device::Cpu));
        assert!(
            unsafe { mi_is_in_heap_region(tensor.data_ptr()) },
            "a tensor's storage"
        );
        // SAFETY: a block allocated, checked and freed here.
        unsafe {
            let block = libc::malloc(64 << 20);
            assert!(
                !block.is_null() && mi_is_in_heap_region(block),
                "a malloc'd block"
            );
            libc::free(block);
        }
    }

    #[test]
    fn a_freed_block_of_256_mib_is_reused_without_page_faults() {
        const BLOCK: usize = 256 << 20;
        let pages = BLOCK / 4096;
        // On a thread of its own, as the update runs (glibc's malloc maps such a block there
        // and unmaps it on free, whatever its settings).
        let faults = std::thread::spawn(|| {
            [(); 2].map(|()| {
                let before = minor_faults_of_this_thread();
                let block = vec![1u8; BLOCK];
                std::hint::black_box(&block);
                drop(block);
                minor_faults_of_this_thread() - before
            })
        })
        .join()
        .expect("the allocating thread");
        // The first block is fresh memory, so it faults (in 4 KiB or, where the kernel gives
        // mimalloc transparent huge pages, 2 MiB pages); the second reuses it.
        assert!(
            faults[0] > 0,
            "the first block faulted none of its {pages} pages"
        );
        assert!(
            faults[1] <= faults[0] / 10,
            "the second block faulted {} times, the first {}",
            faults[1],
            faults[0]
        );
    }
}
