//! The monitor: the pure tick (eval's `tick`, `response`) and the daemon around it.
//!
//! - [`daemon`]: the synchronous core (decoder, watchdog, command protocol, decision
//!   log, the tick behind the [`daemon::Brain`] seam) and its tokio shell.
//! - [`watchdog`]: heartbeat timeout → link lost / recovered.
//! - [`decision_log`]: the JSON-lines decision log.

pub mod daemon;
pub mod decision_log;
pub mod watchdog;
