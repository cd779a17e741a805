//! `driftguard fly`: not built yet (issue 3).

/// Arguments of `driftguard fly`.
#[derive(Debug, clap::Args)]
pub struct FlyArgs {}

/// Run `driftguard fly`.
///
/// # Errors
/// Always, until issue 3 lands.
pub fn run(_args: FlyArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard fly is not built yet (issue 3)")
}
