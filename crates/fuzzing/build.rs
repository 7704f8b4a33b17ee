//! Puts libtorch's folder into the rpath of this crate's test binaries and tools
//! (`gtpcl_build_libtorch`).
fn main() {
    gtpcl_build_libtorch::rpath();
}
