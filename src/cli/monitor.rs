//! `driftguard monitor`: not built yet (issue 6).

/// Arguments of `driftguard monitor`.
#[derive(Debug, clap::Args)]
pub struct MonitorArgs {}

/// Run `driftguard monitor`.
///
/// # Errors
/// Always, until issue 6 lands.
pub fn run(_args: MonitorArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard monitor is not built yet (issue 6)")
}
