//! `driftguard rehearse`: not built yet (issue 6).

/// Arguments of `driftguard rehearse`.
#[derive(Debug, clap::Args)]
pub struct RehearseArgs {}

/// Run `driftguard rehearse`.
///
/// # Errors
/// Always, until issue 6 lands.
pub fn run(_args: RehearseArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard rehearse is not built yet (issue 6)")
}
