//! Stopping runs on request: a cancellation token with its reason, handed to every board task.
//!
//! The CLI cancels it on SIGINT / SIGTERM ("interrupted by SIGINT"). Every wait of a run
//! observes it: the streaming loop ([`super::acquire::stream`]), the board's identification
//! and the rig ([`CancellableRig`]). An interrupted run stops the stream, restores the inputs
//! to the sensors and is stored `aborted` with the reason ([`super::calibrate_with_rig`]).
//! One [`Cancel`] per station process, passed down in [`super::RunContext`]; no global state.

use std::sync::{Arc, OnceLock};

use async_trait::async_trait;
use strapcal_drivers::rig::{Orientation, RateCommand, Rig};
use strapcal_drivers::{Error, ErrorKind};
use tokio_util::sync::CancellationToken;

/// A cancellation token that remembers why it was cancelled. Cheap to clone: clones share
/// the token and the reason.
#[derive(Debug, Clone, Default)]
pub struct Cancel {
    token: CancellationToken,
    reason: Arc<OnceLock<String>>,
    /// The station-wide cancel this one is a child of ([`Cancel::child`]).
    parent: Option<Box<Cancel>>,
}

impl Cancel {
    /// A token nobody has cancelled yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A cancel of one run: cancelled with this one (then with this one's reason), or on its
    /// own (an operator aborting one board from the panel) without touching the others.
    pub fn child(&self) -> Self {
        Self {
            token: self.token.child_token(),
            reason: Arc::default(),
            parent: Some(Box::new(self.clone())),
        }
    }

    /// Cancels every run holding a clone, with `reason` (e.g. "interrupted by SIGINT"); the
    /// first reason given is kept.
    pub fn cancel(&self, reason: impl Into<String>) {
        let _ = self.reason.set(reason.into());
        self.token.cancel();
    }

    /// Whether [`Cancel::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.token.is_cancelled()
    }

    /// Completes once cancelled.
    pub async fn cancelled(&self) {
        self.token.cancelled().await;
    }

    /// Why it was cancelled (`"cancelled"` if not told, or not cancelled yet).
    pub fn reason(&self) -> String {
        match (self.reason.get(), &self.parent) {
            (Some(reason), _) => reason.clone(),
            (None, Some(parent)) if parent.is_cancelled() => parent.reason(),
            (None, _) => "cancelled".to_owned(),
        }
    }

    /// The underlying token, e.g. for a graceful server shutdown.
    pub fn token(&self) -> &CancellationToken {
        &self.token
    }

    /// Runs `work` unless cancelled first: `None` when the cancellation won.
    pub async fn unless_cancelled<T>(&self, work: impl Future<Output = T>) -> Option<T> {
        tokio::select! {
            biased;
            () = self.token.cancelled() => None,
            out = work => Some(out),
        }
    }

    /// The driver error a cancelled wait returns (kind [`ErrorKind::Aborted`]).
    pub fn error(&self, what: &str) -> Error {
        Error::new(ErrorKind::Aborted, format!("{what}: {}", self.reason()))
    }
}

/// A rig whose waits end as soon as the run is cancelled ([`ErrorKind::Aborted`]); `stop`
/// always reaches the rig, so an interrupted run can still stop a turning table.
pub struct CancellableRig<'a> {
    inner: &'a mut dyn Rig,
    cancel: Cancel,
}

impl<'a> CancellableRig<'a> {
    /// Wraps `inner`, observing `cancel`.
    pub fn new(inner: &'a mut dyn Rig, cancel: Cancel) -> Self {
        Self { inner, cancel }
    }

    async fn guarded(
        cancel: &Cancel,
        what: &str,
        work: impl Future<Output = strapcal_drivers::Result<()>>,
    ) -> strapcal_drivers::Result<()> {
        if cancel.is_cancelled() {
            return Err(cancel.error(what));
        }
        cancel
            .unless_cancelled(work)
            .await
            .unwrap_or_else(|| Err(cancel.error(what)))
    }
}

#[async_trait]
impl Rig for CancellableRig<'_> {
    async fn move_to(&mut self, orientation: &Orientation) -> strapcal_drivers::Result<()> {
        Self::guarded(&self.cancel, "rig move", self.inner.move_to(orientation)).await
    }

    async fn set_rate(&mut self, command: &RateCommand) -> strapcal_drivers::Result<()> {
        Self::guarded(&self.cancel, "rig rate", self.inner.set_rate(command)).await
    }

    async fn stop(&mut self) -> strapcal_drivers::Result<()> {
        self.inner.stop().await
    }

    async fn wait_settled(&mut self) -> strapcal_drivers::Result<()> {
        Self::guarded(&self.cancel, "rig wait", self.inner.wait_settled()).await
    }

    fn describe(&self) -> String {
        self.inner.describe()
    }

    async fn position(&mut self, orientation: &Orientation) -> strapcal_drivers::Result<()> {
        Self::guarded(
            &self.cancel,
            "rig position",
            self.inner.position(orientation),
        )
        .await
    }

    async fn rotate(&mut self, command: &RateCommand) -> strapcal_drivers::Result<()> {
        Self::guarded(&self.cancel, "rig rotate", self.inner.rotate(command)).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_cancelled_wait_ends_with_the_reason() {
        let cancel = Cancel::new();
        assert!(!cancel.is_cancelled());
        let waiter = cancel.clone();
        let pending =
            tokio::spawn(
                async move { waiter.unless_cancelled(std::future::pending::<()>()).await },
            );
        cancel.cancel("interrupted by SIGTERM");
        cancel.cancel("a second reason is ignored");
        assert_eq!(pending.await.unwrap(), None);
        assert_eq!(cancel.reason(), "interrupted by SIGTERM");
        let err = cancel.error("rig wait");
        assert_eq!(err.kind(), ErrorKind::Aborted);
        assert!(err.to_string().contains("interrupted by SIGTERM"), "{err}");
    }
}
