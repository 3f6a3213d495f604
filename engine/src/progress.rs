//! Progress reporting from long engine work to whoever shows it (a terminal bar in the CLI, a
//! panel in the app). Engine functions take `&dyn Progress`; [`NoProgress`] ignores it all.

/// Receives progress of one task.
pub trait Progress: Sync {
    /// A new stage of `total` units begins.
    fn begin(&self, stage: &str, total: u64);
    /// `units` more are done.
    fn advance(&self, units: u64);
    /// The stage is finished.
    fn end(&self) {}
    /// Whether the user asked to stop: long work checks it between units and stops early with
    /// [`crate::sim::SimError::Cancelled`] (or its own error of that kind). Default: never.
    fn cancelled(&self) -> bool {
        false
    }
}

/// Ignores progress.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _stage: &str, _total: u64) {}
    fn advance(&self, _units: u64) {}
}
