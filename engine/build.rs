include!("../build-support/rpath.rs");

fn main() {
    embed_libtorch_rpath();
}
