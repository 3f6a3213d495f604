//! Where the project's assets (robot descriptions, tool configs) live on disk.
//!
//! Lookup order: the `P2PT_ASSETS` environment variable, then `assets/` next to the running
//! executable or one of its parent folders, then the source tree this crate was built from.

use std::path::{Path, PathBuf};

/// Environment variable that overrides the assets folder.
pub const ASSETS_ENV: &str = "P2PT_ASSETS";

/// The assets folder (see the module docs for the lookup order).
pub fn asset_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os(ASSETS_ENV) {
        return PathBuf::from(dir);
    }
    if let Ok(exe) = std::env::current_exe() {
        for ancestor in exe.ancestors().skip(1) {
            let candidate = ancestor.join("assets");
            if candidate.join("robots").is_dir() {
                return candidate;
            }
        }
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("assets")
}

/// Path of a file inside the assets folder, e.g. `asset_path("robots/ur10e/ur10e.urdf")`.
pub fn asset_path(relative: impl AsRef<Path>) -> PathBuf {
    asset_dir().join(relative)
}

/// The UR10e + Robotiq 2F-140 URDF the project generates ([`crate::robot::ur10e`]).
pub fn ur10e_urdf() -> PathBuf {
    asset_path("robots/ur10e/ur10e_2f140.urdf")
}
