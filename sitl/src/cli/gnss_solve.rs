//! `driftguard-sitl gnss_solve`: not built yet (issue 2).

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct GnssSolveArgs {}

/// Run it.
///
/// # Errors
/// Always, until issue 2 lands.
pub fn run(_args: GnssSolveArgs) -> anyhow::Result<()> {
    anyhow::bail!("not built yet (issue 2)")
}
