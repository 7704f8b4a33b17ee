//! Puts libtorch's folder into the rpath of this crate's test binaries and tools, so they run
//! without LD_LIBRARY_PATH. torch-sys reports the folder as DEP_TCH_LIBTORCH_LIB.
fn main() {
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
