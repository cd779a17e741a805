//! `driftguard eval`: not built yet (issue 5).

/// Arguments of `driftguard eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {}

/// Run `driftguard eval`.
///
/// # Errors
/// Always, until issue 5 lands.
pub fn run(_args: EvalArgs) -> anyhow::Result<()> {
    anyhow::bail!("driftguard eval is not built yet (issue 5)")
}
