//! `driftguard replay`: not built yet (issue 6).

/// Arguments of `driftguard replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {}

/// Run `driftguard replay`.
///
/// # Errors
/// Always, until issue 6 lands.
pub fn run(_args: ReplayArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard replay is not built yet (issue 6)")
}
