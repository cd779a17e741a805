//! Support for the sitl crate's integration tests: each test file says `mod common;`
//! and compiles its own copy, so helpers that only some files use carry
//! `#[allow(dead_code)]`. `temp.rs` and `process.rs` (standard library only) and
//! `statustext.rs` (the mavlink crate only) serve the root crate's tests too
//! (`tests/common/mod.rs` includes them by path; the root crate may depend on this
//! one, never the reverse).

mod process;
mod statustext;
mod temp;

use std::path::{Path, PathBuf};
use std::process::Command;

#[allow(unused_imports)]
pub use process::{Out, output, output_within};
#[allow(unused_imports)]
pub use statustext::text_of;
#[allow(unused_imports)]
pub use temp::TempDir;

/// `fixtures/<rel>` at the top of the repository (the fixtures both crates share).
#[allow(dead_code)]
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures")
        .join(rel)
}

/// The shared third-party data (`DRIFTGUARD_DATA`, else `../shared/data` beside the
/// repository), or `None` after one line saying the test skips.
#[allow(dead_code)]
pub fn shared_data(rel: &str) -> Option<PathBuf> {
    let root = std::env::var_os("DRIFTGUARD_DATA").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
        PathBuf::from,
    );
    let path = root.join(rel);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipped: {} absent (set DRIFTGUARD_DATA)", path.display());
        None
    }
}

/// The `driftguard-sitl` binary cargo built for these tests.
#[allow(dead_code)]
pub fn sitl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_driftguard-sitl"))
}
