//! `mahppo::runtime::keep_freed_memory`: a large block freed and allocated again costs no page
//! faults, also on a thread other than the main one (the learner's update runs on its own
//! thread). Measured in a child process of this binary, whose main thread calls the function
//! before any other thread starts, as the learner does.

use std::process::Command;

/// Set in the child process.
const CHILD: &str = "SWARMRL_TEST_ALLOCATOR_CHILD";
const TEST: &str = "runtime::a_freed_block_is_reused_without_page_faults_on_another_thread";
/// Larger than a thread arena's 64 MiB heaps and glibc's largest mmap threshold (32 MiB).
const BLOCK: usize = 256 << 20;
const PAGE: usize = 4096;

fn minor_faults_of_this_thread() -> i64 {
    // SAFETY: getrusage writes only the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) },
        0
    );
    usage.ru_minflt
}

/// On a new thread: the page faults of allocating and writing BLOCK bytes, then freeing them,
/// twice.
fn faults_of_two_blocks() -> [i64; 2] {
    std::thread::spawn(|| {
        [(); 2].map(|()| {
            let before = minor_faults_of_this_thread();
            let block = vec![1u8; BLOCK];
            std::hint::black_box(&block);
            drop(block);
            minor_faults_of_this_thread() - before
        })
    })
    .join()
    .expect("the allocating thread")
}

#[test]
fn a_freed_block_is_reused_without_page_faults_on_another_thread() {
    if std::env::var_os(CHILD).is_some() {
        mahppo::runtime::keep_freed_memory();
        let [first, second] = faults_of_two_blocks();
        println!("faults: {first} {second}");
        return;
    }
    // One test thread: libtest runs it on the child's main thread, before any other thread.
    let out = Command::new(std::env::current_exe().expect("this test binary"))
        .args([TEST, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD, "1")
        .output()
        .expect("the child test process");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the child failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let faults: Vec<i64> = stdout
        .lines()
        .find_map(|l| l.split_once("faults: ").map(|(_, counts)| counts))
        .unwrap_or_else(|| panic!("no faults line in the child's output: {stdout}"))
        .split(' ')
        .map(|n| n.parse().expect("a count"))
        .collect();
    let pages = (BLOCK / PAGE) as i64;
    // The first block is fresh memory (so the count is of this thread's faults), the second
    // reuses it.
    assert!(
        faults[0] >= pages / 2,
        "first block: {} faults for {pages} pages",
        faults[0]
    );
    assert!(
        faults[1] <= pages / 100,
        "second block: {} faults for {pages} pages",
        faults[1]
    );
}
