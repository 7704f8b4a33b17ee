//! Puts libtorch's folder into the rpath of the binary (`gtpcl_build_libtorch`), and, when that
//! libtorch has its CUDA part, links it even though no symbol of it is named: CUDA
//! registers itself when the library loads, and without it `--device cuda` would find
//! no GPU on a machine that has one.
fn main() {
    if let Some(dir) = gtpcl_build_libtorch::rpath() {
        if std::path::Path::new(&dir).join("libtorch_cuda.so").exists() {
            println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
        }
    }
}
