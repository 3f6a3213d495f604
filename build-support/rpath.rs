// Shared by the build scripts of the crates that link libtorch (`include!`d, not a module).
//
// torch-sys links libtorch dynamically but embeds no run-time search path in downstream
// binaries, so without this every binary and test would need LD_LIBRARY_PATH. We embed the
// libtorch lib folder as an rpath of this package's binaries, tests and benches.
fn embed_libtorch_rpath() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=LIBTORCH_LIB");
    let lib = std::env::var("LIBTORCH_LIB")
        .or_else(|_| std::env::var("LIBTORCH"))
        .map(std::path::PathBuf::from);
    if let Ok(root) = lib {
        let dir = root.join("lib");
        let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
        if std::env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("windows") {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
        }
    }
}
