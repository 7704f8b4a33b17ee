//! Test support for the workspace's test suites (a dev-dependency only): where the real data,
//! the published weights and the PyTorch reference outside the repository are (`../shared`), and
//! the one rule for a test that needs them and finds them absent. Such a test skips, with a
//! message naming [`SHARED_DATA`], so that a clone without `../shared` passes its tests; where
//! [`REQUIRE_SHARED_DATA`] is set (CI sets it) the skip is a failure naming the missing path, so
//! that CI never skips them silently.
#![deny(missing_docs)]
// A skip tells whoever runs the tests what did not run and why.
#![allow(clippy::print_stderr)]

use std::ffi::OsStr;
use std::fmt;
use std::path::{Path, PathBuf};

/// This test's turn: one test of the test binary at a time holds it. For tests that must not
/// run beside each other's — libtorch's generator is one per process, so a seeded run's draws
/// would interleave with another's (the training-parity tests, the crate's seeded unit
/// tests), or commands that would only contend for the cores (the CLI's). A panicking holder
/// does not poison it for the others. (Under `cargo nextest` every test is a process of its
/// own and the turn is always free.)
pub fn turn() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The variable naming the shared data folder (default: `../shared/data` beside the
/// repository); the weights and the PyTorch reference are found beside it.
pub const SHARED_DATA: &str = "GTPCL_SHARED_DATA";

/// The variable that makes a test's skip for absent shared data a failure (`1`; unset, empty
/// or `0` lets it skip).
pub const REQUIRE_SHARED_DATA: &str = "GTPCL_REQUIRE_SHARED_DATA";

/// The shared data folder: `$GTPCL_SHARED_DATA`, else `../shared/data` beside the repository.
pub fn data_dir() -> PathBuf {
    std::env::var_os(SHARED_DATA).map(PathBuf::from).unwrap_or_else(|| repository().join("../shared/data"))
}

/// `sub` in the shared data folder (`jacquard-samples`, `cornell-raw-frames/01`; `""`: the
/// folder itself) when it is there; otherwise see [`needed`].
#[must_use = "a test that gets None must return: it skips"]
#[track_caller]
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let dir = data_dir();
    needed(if sub.is_empty() { dir } else { dir.join(sub) })
}

/// `rel` in the shared folder, the data folder's parent (`weights/…`,
/// `bench/torch_reference.py`), when it is there; otherwise see [`needed`].
#[must_use = "a test that gets None must return: it skips"]
#[track_caller]
pub fn shared_file(rel: &str) -> Option<PathBuf> {
    needed(beside(&data_dir()).join(rel))
}

/// `path` when it exists. When it does not: `None` after a message naming the path and
/// [`SHARED_DATA`] (the test then returns, skipped), or, where [`REQUIRE_SHARED_DATA`] is set,
/// a panic naming the path and both variables.
#[must_use = "a test that gets None must return: it skips"]
#[track_caller]
pub fn needed(path: PathBuf) -> Option<PathBuf> {
    match check(path, std::env::var_os(REQUIRE_SHARED_DATA).as_deref()) {
        Ok(p) => Some(p),
        Err(m) if m.required => panic!("{m}"),
        Err(m) => {
            eprintln!("{m}");
            None
        }
    }
}

/// A shared file or folder a test needs and did not find.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Missing {
    path: PathBuf,
    /// [`REQUIRE_SHARED_DATA`] is set: the skip is a failure.
    required: bool,
}

impl fmt::Display for Missing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = self.path.display();
        if self.required {
            write!(
                f,
                "{p} is missing and {REQUIRE_SHARED_DATA} is set, so this test may not skip: put the shared \
                 folder there or set {SHARED_DATA} to its data folder"
            )
        } else {
            write!(
                f,
                "skipped: {p} is not here (set {SHARED_DATA} to the shared data folder; \
                 {REQUIRE_SHARED_DATA}=1 makes this skip a failure)"
            )
        }
    }
}

/// The rule, apart from the environment: `require` is the value of [`REQUIRE_SHARED_DATA`].
fn check(path: PathBuf, require: Option<&OsStr>) -> Result<PathBuf, Missing> {
    if path.exists() {
        return Ok(path);
    }
    let required = require.is_some_and(|v| !v.is_empty() && v != "0");
    Err(Missing { path, required })
}

/// The repository's root (this crate is `crates/testing`).
fn repository() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().and_then(Path::parent).map_or_else(|| here.join("../.."), Path::to_path_buf)
}

/// The folder holding `dir`: its parent when its last component is a name, else `dir/..`.
fn beside(dir: &Path) -> PathBuf {
    match (dir.file_name(), dir.parent()) {
        (Some(_), Some(parent)) => parent.to_path_buf(),
        _ => dir.join(".."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_path_skips_naming_the_variable_unless_required() {
        let gone = PathBuf::from("/no/such/shared/data/jacquard-samples");
        let skip = check(gone.clone(), None).unwrap_err();
        assert!(!skip.required);
        let m = skip.to_string();
        assert!(m.starts_with("skipped: /no/such/shared/data/jacquard-samples is not here"), "{m}");
        assert!(m.contains("GTPCL_SHARED_DATA") && m.contains("GTPCL_REQUIRE_SHARED_DATA=1"), "{m}");
        for off in ["", "0"] {
            assert!(!check(gone.clone(), Some(OsStr::new(off))).unwrap_err().required, "{off:?}");
        }
        let fail = check(gone.clone(), Some(OsStr::new("1"))).unwrap_err();
        assert!(fail.required);
        let m = fail.to_string();
        assert!(m.starts_with("/no/such/shared/data/jacquard-samples is missing"), "{m}");
        assert!(m.contains("GTPCL_REQUIRE_SHARED_DATA is set") && m.contains("GTPCL_SHARED_DATA to"), "{m}");
        let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        assert_eq!(check(here.clone(), Some(OsStr::new("1"))), Ok(here));
    }

    #[test]
    #[should_panic(expected = "GTPCL_REQUIRE_SHARED_DATA is set")]
    fn a_required_missing_path_panics() {
        // The variable is this process's own: no other test here reads it.
        std::env::set_var(REQUIRE_SHARED_DATA, "1");
        let _ = needed(PathBuf::from("/no/such/shared/weights/x.pt"));
    }

    #[test]
    fn the_shared_folder_is_beside_the_data_folder() {
        assert_eq!(beside(Path::new("/x/shared/data")), PathBuf::from("/x/shared"));
        assert_eq!(beside(Path::new("/x/shared/data/")), PathBuf::from("/x/shared"));
        assert_eq!(beside(Path::new("/x/data/..")), PathBuf::from("/x/data/../.."));
        assert_eq!(repository().join("crates/testing"), PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    }
}
