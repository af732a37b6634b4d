//! Who owns a run directory: one learner process at a time, by an exclusive OS file lock on
//! `RUN_DIR/run.lock` held for the process's life (released by the OS however it ends, so a
//! SIGKILL'd learner never leaves a stale lock). The lock file holds the owner's pid, which a
//! refused second learner names.

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::LearnerError;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = "run.lock";

/// An exclusive claim on a run directory; released when dropped (or the process ends).
#[derive(Debug)]
pub struct RunLock {
    dir: PathBuf,
    _file: File,
}

impl RunLock {
    /// Claims `dir` (created if missing): [`LearnerError::RunLocked`] names the pid of the
    /// process holding it.
    pub fn acquire(dir: &Path) -> Result<Self, LearnerError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LearnerError::Io { path, source }
        };
        fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut owner = String::new();
                let _ = file.read_to_string(&mut owner);
                return Err(LearnerError::RunLocked {
                    dir: dir.to_path_buf(),
                    owner: owner.trim().parse().ok(),
                });
            }
            Err(fs::TryLockError::Error(e)) => return Err(io(&path)(e)),
        }
        file.set_len(0).map_err(io(&path))?;
        file.seek(SeekFrom::Start(0)).map_err(io(&path))?;
        writeln!(file, "{}", std::process::id()).map_err(io(&path))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            _file: file,
        })
    }

    /// The directory claimed.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_claim_is_refused_naming_the_owner_and_freed_on_drop() {
        let dir = std::env::temp_dir().join(format!("swarmrl-lock-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let first = RunLock::acquire(&dir).unwrap();
        assert_eq!(first.dir(), dir);
        // Another open file description conflicts just as another process would.
        match RunLock::acquire(&dir) {
            Err(LearnerError::RunLocked { owner, .. }) => {
                assert_eq!(owner, Some(std::process::id()));
            }
            other => panic!("expected RunLocked, got {other:?}"),
        }
        assert!(mahppo::checkpoint::is_run_dir(&dir));
        drop(first);
        RunLock::acquire(&dir).expect("free again after the owner is gone");
        let _ = fs::remove_dir_all(&dir);
    }
}
