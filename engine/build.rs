//! Build script: embeds the libtorch rpath (see build-support/rpath.rs).

include!("../build-support/rpath.rs");

fn main() {
    embed_libtorch_rpath();
}
