//! `driftguard-sitl run`: not built yet (issue 2).

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct RunArgs {}

/// Run it.
///
/// # Errors
/// Always, until issue 2 lands.
pub fn run(_args: RunArgs) -> anyhow::Result<()> {
    anyhow::bail!("not built yet (issue 2)")
}
