//! `driftguard detect`: not built yet (issue 4).

/// Arguments of `driftguard detect`.
#[derive(Debug, clap::Args)]
pub struct DetectArgs {}

/// Run `driftguard detect`.
///
/// # Errors
/// Always, until issue 4 lands.
pub fn run(_args: DetectArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard detect is not built yet (issue 4)")
}
