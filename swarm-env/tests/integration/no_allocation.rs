//! `step` allocates nothing (issue requirement), checked with a counting global allocator.
//! Only allocations made on this test's own thread are counted (the test harness allocates on
//! its own threads whenever it likes).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use swarm_env::{Config, JointAction, Policy, RandomPolicy, SwarmEnv, VecEnv};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as our caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_and_resetting_allocate_nothing() {
    COUNTING.with(|c| c.set(true));
    for config in [Config::default(), Config::with_counts(10, 100, 10)] {
        let mut env = SwarmEnv::new(config.clone()).unwrap();
        let mut policy = RandomPolicy::new(&config, 0);
        let mut actions = Vec::new();
        let mut action = JointAction::idle(&config);
        let mut obs = env.reset(1).to_vec();
        for _ in 0..config.slots_per_episode {
            policy.act(&obs, &mut action);
            actions.push(action.clone());
        }
        obs.clear();
        let mut vec_env = VecEnv::new(&config, 8, 0).unwrap();
        let batch = vec![actions[0].clone(); 8];

        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for episode in 0..3 {
            env.reset(episode);
            for a in &actions {
                env.step(a).unwrap();
            }
        }
        for _ in 0..2 * config.slots_per_episode {
            vec_env.step(&batch).unwrap(); // includes two auto-resets of every env
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "allocations during steps");
        // The counter does see allocations.
        let probe = std::hint::black_box(vec![0u8; 16]);
        assert!(ALLOCATIONS.load(Ordering::Relaxed) > after);
        drop(probe);
    }
}
