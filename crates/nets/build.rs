//! Puts libtorch's folder into the rpath of this crate's test binaries
//! (`gtpcl_build_libtorch`), and compiles `csrc/autocast.cpp`, the CPU-autocast switch tch does not expose, against
//! libtorch's headers beside that folder.
fn main() {
    println!("cargo:rerun-if-changed=csrc/autocast.cpp");
    let Some(dir) = gtpcl_build_libtorch::rpath() else {
        panic!("torch-sys did not report libtorch's folder (DEP_TCH_LIBTORCH_LIB); run scripts/setup.sh")
    };
    let include = std::path::Path::new(&dir).parent().expect("libtorch/lib has a parent").join("include");
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .include(&include)
        .include(include.join("torch/csrc/api/include"))
        .define("_GLIBCXX_USE_CXX11_ABI", "1")
        .flag_if_supported("-w")
        .file("csrc/autocast.cpp")
        .compile("gtpcl_autocast");
}
