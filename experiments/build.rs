//! Lets binaries and tests of this crate find libtorch at run time with nothing exported: an
//! rpath to $LIBTORCH/lib (set by .cargo/config.toml). A link argument, not RUSTFLAGS, which
//! CI may override.
fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Ok(libtorch) = std::env::var("LIBTORCH") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{libtorch}/lib");
    }
}
