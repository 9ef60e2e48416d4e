//! What the bridge makes of the controller's error frames during a run:
//! a bus-off, or frames nobody acknowledges (or a broken wire), end the run
//! with the decoded cause instead of the "ESC offline" it would turn into;
//! an error-passive or noisy bus is reported once per new condition and the
//! run goes on.

use crate::can_error::{ErrorFrame, ErrorReport, Severity};

/// The error frames seen so far.
#[derive(Clone, Debug, Default)]
pub(super) struct BusErrors {
    /// The first report that ends the run.
    fatal: Option<ErrorReport>,
    /// Reports not yet taken by the shell.
    news: Vec<ErrorReport>,
    /// The texts already reported, so a flood reports once.
    seen: Vec<String>,
    /// Error frames received.
    pub(super) count: u64,
}

impl BusErrors {
    pub(super) fn accept(&mut self, frame: &ErrorFrame) {
        self.count = self.count.saturating_add(1);
        let report = frame.decode();
        if matches!(report.severity, Severity::BusOff | Severity::NotHeard) && self.fatal.is_none()
        {
            self.fatal = Some(report.clone());
        }
        // The counters change with every frame: compare without them.
        let key = ErrorReport {
            counters: None,
            ..report.clone()
        }
        .to_string();
        if !self.seen.contains(&key) && self.seen.len() < 64 {
            self.seen.push(key);
            self.news.push(report);
        }
    }

    pub(super) fn fatal(&self) -> Option<&ErrorReport> {
        self.fatal.as_ref()
    }

    pub(super) fn take_news(&mut self) -> Vec<ErrorReport> {
        std::mem::take(&mut self.news)
    }
}
