//! Who owns a run directory, and a transport service: one learner process at a time each, by
//! an exclusive OS file lock held for the process's life (released by the OS however it ends,
//! so a SIGKILL'd learner never leaves a stale lock): `RUN_DIR/run.lock` for the run, and
//! `$TMPDIR/swarmrl-service-<name>.lock` for the iceoryx2 service prefix. A lock file holds
//! its owner's pid, which a refused second learner names.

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

/// An exclusive lock on `path` with the pid written in it, or the pid of its holder.
fn lock_file(path: &Path) -> Result<Result<File, Option<u32>>, std::io::Error> {
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            let mut owner = String::new();
            let _ = file.read_to_string(&mut owner);
            return Ok(Err(owner.trim().parse().ok()));
        }
        Err(fs::TryLockError::Error(e)) => return Err(e),
    }
    file.set_len(0)?;
    file.seek(SeekFrom::Start(0))?;
    writeln!(file, "{}", std::process::id())?;
    Ok(Ok(file))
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
        match lock_file(&path).map_err(io(&path))? {
            Ok(file) => Ok(Self {
                dir: dir.to_path_buf(),
                _file: file,
            }),
            Err(owner) => Err(LearnerError::RunLocked {
                dir: dir.to_path_buf(),
                owner,
            }),
        }
    }

    /// The directory claimed.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

/// The claim of a learner on a transport service prefix: its actors are its own. Its file is
/// removed when the claim is dropped (a SIGKILLed learner's stays, unlocked, and is reused).
#[derive(Debug)]
pub struct ServiceLock {
    path: PathBuf,
    _file: File,
}

impl Drop for ServiceLock {
    fn drop(&mut self) {
        // Still locked here, so no other learner holds it; one that opens the path after this
        // creates and locks a new file.
        let _ = fs::remove_file(&self.path);
    }
}

impl ServiceLock {
    /// The lock file of `service` (in the system's temporary directory, where iceoryx2 keeps
    /// its files too: one machine, one set of services).
    pub fn path(service: &str) -> PathBuf {
        let safe: String = service
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        std::env::temp_dir().join(format!("swarmrl-service-{safe}.lock"))
    }

    /// Claims `service`: [`LearnerError::ServiceInUse`] names the pid of the learner on it.
    pub fn acquire(service: &str) -> Result<Self, LearnerError> {
        let path = Self::path(service);
        match lock_file(&path).map_err(|source| LearnerError::Io {
            path: path.clone(),
            source,
        })? {
            Ok(file) => Ok(Self { path, _file: file }),
            Err(owner) => Err(LearnerError::ServiceInUse {
                service: service.to_string(),
                owner,
            }),
        }
    }
}

/// The service prefix of a run whose `--service` was not given: unique to the run directory
/// (its absolute path's hash), so two runs on one machine never meet.
pub fn default_service(run_dir: &Path) -> String {
    let absolute = std::path::absolute(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    let hash = protocol::stable_hash(absolute.as_os_str().as_encoded_bytes());
    format!("swarmrl-{:08x}", hash as u32)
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

    #[test]
    fn one_learner_per_service_and_each_run_its_own_default_service() {
        let service = format!("own-test-{}", std::process::id());
        let first = ServiceLock::acquire(&service).unwrap();
        match ServiceLock::acquire(&service) {
            Err(LearnerError::ServiceInUse { owner, .. }) => {
                assert_eq!(owner, Some(std::process::id()))
            }
            other => panic!("expected ServiceInUse, got {other:?}"),
        }
        drop(first);
        assert!(
            !ServiceLock::path(&service).exists(),
            "removed with the claim"
        );
        drop(ServiceLock::acquire(&service).unwrap());
        assert!(!ServiceLock::path(&service).exists());
        let (a, b) = (Path::new("runs/a"), Path::new("runs/b"));
        assert_ne!(default_service(a), default_service(b));
        assert_eq!(default_service(a), default_service(a));
        assert!(default_service(a).starts_with("swarmrl-"));
    }
}
