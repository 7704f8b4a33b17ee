//! What the build scripts of the crates that link libtorch (`gtpcl-nets`, `gtpcl-learn`,
//! `gtpcl`, `gtpcl-fuzzing`) share: torch-sys reports libtorch's folder as
//! `DEP_TCH_LIBTORCH_LIB` to the crates that depend on it, and each puts it into the rpath
//! of its binaries (tests, tools), so that they run without `LD_LIBRARY_PATH`.
//! Build scripts talk to cargo on stdout; that is what this crate is for.
#![allow(clippy::print_stdout)]

/// libtorch's `lib` folder as torch-sys reported it, when it did.
pub fn libtorch_lib() -> Option<String> {
    std::env::var("DEP_TCH_LIBTORCH_LIB").ok()
}

/// Puts libtorch's folder into the rpath of the crate's binaries and gives the folder.
pub fn rpath() -> Option<String> {
    let dir = libtorch_lib()?;
    println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    Some(dir)
}
