//! What any binary linking libtorch from a PyPI wheel needs (the workspace's own crates get it from
//! smf-build, which a user's crate does not have): an rpath to libtorch's folder so the binary
//! starts without LD_LIBRARY_PATH, and `--no-as-needed` so `libtorch_cuda.so` stays linked and
//! CUDA is available.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        if let Some(lib) = std::env::var_os("DEP_TCH_LIBTORCH_LIB") {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{}", std::path::Path::new(&lib).display());
        }
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed");
        println!("cargo:rustc-link-arg=-ltorch");
    }
}
