//! The operator panel's runs: calibrations started from the browser, followed live and
//! answered there.
//!
//! A [`Panel`] is owned by the HTTP server (one per [`crate::http::AppState`]). It starts a
//! run as one station task ([`crate::station::calibrate_with_rig`], the same code as
//! `strapcal calibrate`) whose [`Progress`](crate::station::Progress) sink and rig prompt
//! write into a [`LiveRun`]; every change bumps one `watch` channel that the server-sent
//! event streams follow (`src/http/panel.rs`). Abort cancels the run's own [`Cancel`] (a
//! child of the panel's): the same teardown as Ctrl-C in the terminal — stream stopped,
//! inputs back to the sensors, the run stored `aborted`, nothing made current. Shutting the
//! server down aborts every run the same way and waits for them to be stored.
//!
//! Modules: `live` (one run's state and progress sink), `prompt` (the browser's operator
//! prompt rig), `drawing` (the block in a prompt's orientation), `start` (what a start
//! request may name).

pub mod drawing;
pub mod live;
pub mod prompt;
mod start;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{Semaphore, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::config::Config;
use crate::station::Cancel;
use crate::storage::Store;
pub use live::{Answer, LiveRun, LiveRunView, LiveState};
pub use start::{BoardOption, StartRequest};

/// Ended runs kept on the panel (the newest); the database keeps them all.
const KEPT_ENDED: usize = 20;

/// Event streams open at once (each is one browser tab).
pub const MAX_STREAMS: usize = 64;

/// How long shutting down waits for the runs to be stored `aborted`.
const SHUTDOWN_WAIT: Duration = Duration::from_secs(30);

/// A start, abort or answer the panel refuses.
#[derive(Debug, thiserror::Error)]
pub enum PanelError {
    /// The request names something invalid (a board selector, procedure, serial, answer).
    #[error("{0}")]
    Invalid(String),
    /// No such live run, or no such open question.
    #[error("{0}")]
    NotFound(String),
    /// It cannot be done now (the board is already running, the question was answered).
    #[error("{0}")]
    Conflict(String),
}

/// The panel's settings.
#[derive(Debug, Clone)]
pub struct PanelSettings {
    /// The configurations a run may be started with, by name (the first is the default).
    pub configs: Vec<(String, Config)>,
    /// Whether prompts are also asked on the server's terminal (stdin/stdout); the first
    /// answer wins (`strapcal serve --terminal-prompts`).
    pub terminal_prompts: bool,
}

impl Default for PanelSettings {
    fn default() -> Self {
        Self {
            configs: vec![("default".to_owned(), Config::default())],
            terminal_prompts: false,
        }
    }
}

struct Inner {
    store: Store,
    settings: PanelSettings,
    runs: Mutex<Vec<Arc<LiveRun>>>,
    next_id: AtomicU64,
    changed: watch::Sender<u64>,
    /// Parent of every run's cancel.
    station: Cancel,
    /// Ends the event streams (server shutdown).
    closing: CancellationToken,
    tasks: TaskTracker,
    streams: Arc<Semaphore>,
}

/// The runs started from the panel. Cheap to clone.
#[derive(Clone)]
pub struct Panel {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Panel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Panel")
            .field(
                "runs",
                &self.inner.runs.lock().map(|r| r.len()).unwrap_or(0),
            )
            .finish()
    }
}

impl Panel {
    /// A panel starting its runs against `store`.
    pub fn new(store: Store, settings: PanelSettings) -> Self {
        Self {
            inner: Arc::new(Inner {
                store,
                settings,
                runs: Mutex::new(Vec::new()),
                next_id: AtomicU64::new(1),
                changed: watch::channel(0).0,
                station: Cancel::new(),
                closing: CancellationToken::new(),
                tasks: TaskTracker::new(),
                streams: Arc::new(Semaphore::new(MAX_STREAMS)),
            }),
        }
    }

    fn runs(&self) -> std::sync::MutexGuard<'_, Vec<Arc<LiveRun>>> {
        self.inner.runs.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Every live run's view, oldest first.
    pub fn snapshot(&self) -> Vec<LiveRunView> {
        self.runs().iter().map(|r| r.view()).collect()
    }

    /// The live run `id`.
    pub fn run(&self, id: u64) -> Result<Arc<LiveRun>, PanelError> {
        self.runs()
            .iter()
            .find(|r| r.view().id == id)
            .cloned()
            .ok_or_else(|| PanelError::NotFound(format!("no live run {id} on this station")))
    }

    /// A receiver told of every change (its value is only a counter).
    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.inner.changed.subscribe()
    }

    /// A permit for one event stream; `None` when [`MAX_STREAMS`] are open.
    pub fn stream_permit(&self) -> Option<tokio::sync::OwnedSemaphorePermit> {
        self.inner.streams.clone().try_acquire_owned().ok()
    }

    /// Cancelled when the server shuts down: event streams end on it.
    pub fn closing(&self) -> CancellationToken {
        self.inner.closing.clone()
    }

    /// The configurations' names, default first.
    pub fn config_names(&self) -> Vec<String> {
        self.inner
            .settings
            .configs
            .iter()
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// The boards the page offers.
    pub fn board_options(&self) -> Vec<BoardOption> {
        start::board_options(&self.inner.settings.configs)
    }

    /// Starts `request` for `actor` (`user:NAME` / `token:ID`): the live run's id. The run
    /// goes on in its own task; its progress is on the panel.
    pub fn start(&self, request: &StartRequest, actor: &str) -> Result<u64, PanelError> {
        let plan = start::plan(request, &self.inner.settings)?;
        let board = plan.selector.to_string();
        let id = self.inner.next_id.fetch_add(1, Ordering::Relaxed);
        let view = LiveRunView {
            id,
            board: board.clone(),
            procedure: plan.procedure.as_str().to_owned(),
            rig: plan.rig_name(),
            config: plan.config_name.clone(),
            started_by: actor.to_owned(),
            expected_serial: plan.expected_serial.as_ref().map(|s| s.to_string()),
            serial: None,
            run_id: None,
            state: LiveState::Starting,
            message: None,
            started_unix_ms: live::unix_ms(),
            ended_unix_ms: None,
            step: None,
            steps_begun: 0,
            step_samples: 0,
            step_total: 0,
            step_rate_hz: None,
            step_eta_s: None,
            channels: Vec::new(),
            sample_unix_ms: None,
            events: Vec::new(),
            event_count: 0,
            prompt: None,
        };
        let run = Arc::new(LiveRun::new(
            view,
            self.inner.station.child(),
            self.inner.changed.clone(),
        ));
        {
            let mut runs = self.runs();
            if runs.iter().any(|r| {
                let v = r.view();
                v.board == board && !v.state.ended()
            }) {
                return Err(PanelError::Conflict(format!(
                    "board {board} is already running a calibration"
                )));
            }
            runs.push(run.clone());
            let ended: Vec<usize> = runs
                .iter()
                .enumerate()
                .filter(|(_, r)| r.view().state.ended())
                .map(|(i, _)| i)
                .collect();
            for &i in ended.iter().rev().skip(KEPT_ENDED) {
                runs.remove(i);
            }
        }
        self.inner.changed.send_modify(|v| *v = v.wrapping_add(1));
        let store = self.inner.store.clone();
        let terminal = self.inner.settings.terminal_prompts;
        let actor = actor.to_owned();
        self.inner.tasks.spawn(async move {
            start::run(plan, run, store, terminal, actor).await;
        });
        Ok(id)
    }

    /// Aborts live run `id` on behalf of `actor`.
    pub fn abort(&self, id: u64, actor: &str) -> Result<(), PanelError> {
        let run = self.run(id)?;
        if run.view().state.ended() {
            return Err(PanelError::Conflict(format!(
                "live run {id} has already ended"
            )));
        }
        run.cancel
            .cancel(format!("aborted from the panel by {actor}"));
        Ok(())
    }

    /// Answers question `seq` of live run `id`.
    pub fn answer(&self, id: u64, seq: u64, answer: Answer) -> Result<(), PanelError> {
        let run = self.run(id)?;
        if run.answer(seq, answer) {
            Ok(())
        } else {
            Err(PanelError::Conflict(format!(
                "question {seq} of live run {id} is not open (answered already, or withdrawn)"
            )))
        }
    }

    /// Ends the event streams and aborts every run ("the station server is shutting
    /// down"), then waits (at most 30 s) until they are stored.
    pub async fn shutdown(&self) {
        self.inner.closing.cancel();
        self.inner
            .station
            .cancel("the station server is shutting down");
        self.inner.tasks.close();
        if tokio::time::timeout(SHUTDOWN_WAIT, self.inner.tasks.wait())
            .await
            .is_err()
        {
            tracing::warn!("panel runs still running after {SHUTDOWN_WAIT:?} of shutdown");
        }
    }
}
