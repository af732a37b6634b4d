//! iceoryx2's root directory (issue 15): another user's directory, or one others may write to,
//! is refused before any node is created, naming the owner and what to do.

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;

use protocol::transport::ipc::{check_root, effective_uid, IpcActor, IpcSettings, ROOT_ENV};
use protocol::transport::TransportError;

/// A uid that is not this process's.
const OTHER_UID: u32 = 65534;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarmrl-ipc-root-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    dir
}

fn refusal(root: &std::path::Path, uid: u32) -> String {
    match check_root(root, uid) {
        Err(e @ TransportError::UnsafeRoot { .. }) => e.to_string(),
        other => panic!("{} was not refused: {other:?}", root.display()),
    }
}

#[test]
fn an_absent_or_own_private_root_is_accepted() {
    let dir = scratch("own");
    let uid = effective_uid();
    check_root(&dir, uid).unwrap();
    check_root(&dir.join("not-yet"), uid).unwrap();
    // iceoryx2's own mode for the directories it creates.
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
    check_root(&dir, uid).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn another_users_root_is_refused_naming_the_owner_and_the_way_out() {
    let dir = scratch("foreign");
    // The directory is this user's; to the check, a process of uid OTHER_UID is "another
    // user" (no root needed to see that side).
    let err = refusal(&dir, OTHER_UID);
    let me = effective_uid();
    assert!(
        err.contains(&format!("another user (uid {me})"))
            && err.contains(&format!("this one (uid {OTHER_UID})")),
        "{err}"
    );
    assert!(
        err.contains(ROOT_ENV) && err.contains(&dir.display().to_string()),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_root_others_may_write_to_or_that_is_not_a_plain_directory_is_refused() {
    let dir = scratch("loose");
    let uid = effective_uid();
    for mode in [0o777, 0o770, 0o1777, 0o702] {
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(mode)).unwrap();
        let err = refusal(&dir, uid);
        assert!(err.contains(&format!("mode {mode:o}")), "{err}");
    }
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    let file = dir.join("file");
    std::fs::write(&file, "").unwrap();
    assert!(refusal(&file, uid).contains("not a directory"));
    let link = dir.join("link");
    std::os::unix::fs::symlink(&dir, &link).unwrap();
    assert!(refusal(&link, uid).contains("symbolic link"));
    assert!(refusal(std::path::Path::new("relative/iceoryx2"), uid).contains("absolute"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn opening_a_port_under_a_refused_root_fails_before_iceoryx2_is_touched() {
    let dir = scratch("port");
    let root = dir.join("iceoryx2");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
    let settings = IpcSettings {
        root: root.clone(),
        ..IpcSettings::new(format!("swarmrl-ipc-root-{}", std::process::id()))
    };
    match IpcActor::new(&settings, 0) {
        Err(TransportError::UnsafeRoot { root: r, .. }) => assert_eq!(r, root),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("opened under a world-writable root"),
    }
    assert_eq!(
        std::fs::read_dir(&root).unwrap().count(),
        0,
        "iceoryx2 wrote into it"
    );

    // A fresh private root works end to end: iceoryx2 creates it and its files there.
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
    let settings = IpcSettings {
        root: dir.join("private"),
        ..settings
    };
    let actor = IpcActor::new(&settings, 0).unwrap();
    assert!(std::fs::read_dir(dir.join("private")).unwrap().count() > 0);
    drop(actor);
    let _ = std::fs::remove_dir_all(&dir);
}
