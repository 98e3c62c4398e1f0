// Shared by the build scripts of every package whose binaries or tests link libtorch (through
// tch): it records libtorch's folder as the run-time search path of those executables, so they
// start without LD_LIBRARY_PATH. LIBTORCH comes from the environment or from .cargo/config.toml.
fn libtorch_rpath() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(dir) = std::env::var("LIBTORCH") {
        let lib = std::path::Path::new(&dir).join("lib");
        let lib = lib.canonicalize().unwrap_or(lib);
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    }
}
