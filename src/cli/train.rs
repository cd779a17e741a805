//! `driftguard train`: not built yet (issue 3).

/// Arguments of `driftguard train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {}

/// Run `driftguard train`.
///
/// # Errors
/// Always, until issue 3 lands.
pub fn run(_args: TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard train is not built yet (issue 3)")
}
