//! One run the panel started, as the browser sees it: its state behind a lock, the
//! [`Progress`] sink that fills it from the station task, and the view sent to browsers.
//!
//! Times are wall-clock Unix milliseconds (UTC) so that a browser can localize them and
//! measure how long a sample took to reach it (`sample_unix_ms`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use serde::Serialize;
use tokio::sync::{oneshot, watch};

use crate::station::Cancel;
use crate::station::progress::{EventTap, Progress};
use crate::storage::RunEvent;

/// Events kept per live run (the newest); the stored run keeps them all.
const MAX_EVENTS: usize = 50;

/// Wall-clock now, Unix milliseconds.
pub(crate) fn unix_ms() -> i64 {
    chrono::Utc::now().timestamp_millis()
}

/// Where a live run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LiveState {
    /// Opening the board and identifying it.
    Starting,
    /// The procedure runs.
    Running,
    /// Passed and stored.
    Passed,
    /// Failed (stored, unless it failed before a run was begun).
    Failed,
    /// Aborted (from the panel, the terminal, or the server shutting down).
    Aborted,
}

impl LiveState {
    /// Whether the run has ended.
    pub fn ended(self) -> bool {
        matches!(self, Self::Passed | Self::Failed | Self::Aborted)
    }
}

/// A channel's latest mean and scatter within the current step.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelLive {
    /// Channel name.
    pub name: String,
    /// Mean of the step's observed samples, volts.
    pub mean_v: f64,
    /// Their standard deviation, volts (0 with fewer than two).
    pub sd_v: f64,
    /// How many were observed (one per arriving batch: its last sample).
    pub n: u64,
    #[serde(skip)]
    m2: f64,
}

/// What the operator is asked right now.
#[derive(Debug, Clone, Serialize)]
pub struct PromptView {
    /// Increases with every question of the run: an answer names the question it answers.
    pub seq: u64,
    /// `position`, `rate` or `stop`.
    pub kind: &'static str,
    /// What to do.
    pub instruction: String,
    /// What the operator confirms.
    pub condition: String,
    /// The block's orientation asked for (C_b←n, rows), for the drawing; the last one for a
    /// rate or stop question.
    #[serde(skip)]
    pub c_block_from_ned: Option<[[f64; 3]; 3]>,
    /// For a rate question: the block axis (`X`, `Y`, `Z`) and the rate, °/s.
    pub rate: Option<(String, f64)>,
}

/// The operator's answer to a prompt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Answer {
    /// Done as asked.
    Continue,
    /// Ask again (the question and its drawing are shown anew).
    Repeat,
    /// Abort the run.
    Abort,
}

/// Everything the browser is shown of one live run.
#[derive(Debug, Clone, Serialize)]
pub struct LiveRunView {
    /// The panel's id of the run (not the stored run id).
    pub id: u64,
    /// The board selector it runs on.
    pub board: String,
    /// The procedure.
    pub procedure: String,
    /// The rig choice (`auto`, `prompt`).
    pub rig: String,
    /// The configuration's name.
    pub config: String,
    /// Who started it (`user:NAME` or `token:ID`).
    pub started_by: String,
    /// The serial entered as a cross-check.
    pub expected_serial: Option<String>,
    /// The serial the board identified with.
    pub serial: Option<String>,
    /// The stored run, once begun.
    pub run_id: Option<i64>,
    /// Where it is.
    pub state: LiveState,
    /// Why it did not pass, or the final message.
    pub message: Option<String>,
    /// When it was started / ended, Unix ms.
    pub started_unix_ms: i64,
    /// When it ended, Unix ms.
    pub ended_unix_ms: Option<i64>,
    /// The current step (procedure step name as stored with measurements and events).
    pub step: Option<String>,
    /// Steps begun so far.
    pub steps_begun: u64,
    /// Samples of the current step done / to do.
    pub step_samples: u64,
    /// Samples the current step takes.
    pub step_total: u64,
    /// Samples per second in the current step, as measured.
    pub step_rate_hz: Option<f64>,
    /// Seconds left in the current step at that rate.
    pub step_eta_s: Option<f64>,
    /// Latest means and scatter, per channel.
    pub channels: Vec<ChannelLive>,
    /// When the latest batch of samples arrived at the station, Unix ms.
    pub sample_unix_ms: Option<i64>,
    /// The newest events (warnings, repeats, rejected stages), oldest first.
    pub events: Vec<RunEvent>,
    /// How many events in all.
    pub event_count: u64,
    /// The question waiting for an answer.
    pub prompt: Option<PromptView>,
}

/// The live state of one run, shared by its station task, its rig and the HTTP handlers.
pub struct LiveRun {
    view: Mutex<LiveRunView>,
    step_started: Mutex<Option<Instant>>,
    /// Stops this run only.
    pub cancel: Cancel,
    pending: Mutex<Option<(u64, oneshot::Sender<Answer>)>>,
    questions: AtomicU64,
    changed: watch::Sender<u64>,
}

impl LiveRun {
    pub(crate) fn new(view: LiveRunView, cancel: Cancel, changed: watch::Sender<u64>) -> Self {
        Self {
            view: Mutex::new(view),
            step_started: Mutex::new(None),
            cancel,
            pending: Mutex::new(None),
            questions: AtomicU64::new(0),
            changed,
        }
    }

    fn lock(&self) -> MutexGuard<'_, LiveRunView> {
        self.view.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Changes the view with `f` and tells every browser.
    pub(crate) fn update(&self, f: impl FnOnce(&mut LiveRunView)) {
        f(&mut self.lock());
        self.changed.send_modify(|v| *v = v.wrapping_add(1));
    }

    /// A copy of the view.
    pub fn view(&self) -> LiveRunView {
        self.lock().clone()
    }

    /// Asks `prompt` and returns the receiver of its answer; the previous question, if
    /// still open, is withdrawn.
    pub(crate) fn ask(&self, mut prompt: PromptView) -> (u64, oneshot::Receiver<Answer>) {
        let (tx, rx) = oneshot::channel();
        let seq = self.questions.fetch_add(1, Ordering::Relaxed) + 1;
        prompt.seq = seq;
        *self.pending.lock().unwrap_or_else(|p| p.into_inner()) = Some((seq, tx));
        self.update(|v| v.prompt = Some(prompt));
        (seq, rx)
    }

    /// Withdraws question `seq` (answered, or answered elsewhere).
    pub(crate) fn withdraw(&self, seq: u64) {
        let mut pending = self.pending.lock().unwrap_or_else(|p| p.into_inner());
        if pending.as_ref().is_some_and(|(s, _)| *s == seq) {
            *pending = None;
        }
        drop(pending);
        self.update(|v| {
            if v.prompt.as_ref().is_some_and(|p| p.seq == seq) {
                v.prompt = None;
            }
        });
    }

    /// Answers question `seq`: `false` when it is not the open question (answered already,
    /// or withdrawn).
    pub fn answer(&self, seq: u64, answer: Answer) -> bool {
        let mut pending = self.pending.lock().unwrap_or_else(|p| p.into_inner());
        match pending.take() {
            Some((s, tx)) if s == seq => tx.send(answer).is_ok(),
            other => {
                *pending = other;
                false
            }
        }
    }
}

/// The [`Progress`] sink of a live run.
pub struct LiveProgress(pub Arc<LiveRun>);

impl Progress for LiveProgress {
    fn begin(&self, step: &str, total_samples: u64) {
        *self
            .0
            .step_started
            .lock()
            .unwrap_or_else(|p| p.into_inner()) = Some(Instant::now());
        self.0.update(|v| {
            v.state = LiveState::Running;
            v.step = Some(step.to_owned());
            v.steps_begun += 1;
            v.step_samples = 0;
            v.step_total = total_samples;
            v.step_rate_hz = None;
            v.step_eta_s = None;
            v.channels.clear();
        });
    }

    fn advance(&self, samples: u64) {
        let elapsed_s = self
            .0
            .step_started
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .map(|t| t.elapsed().as_secs_f64());
        self.0.update(|v| {
            v.step_samples = (v.step_samples + samples).min(v.step_total);
            v.sample_unix_ms = Some(unix_ms());
            if let Some(elapsed_s) = elapsed_s.filter(|s| *s > 0.0) {
                let rate_hz = v.step_samples as f64 / elapsed_s;
                v.step_rate_hz = Some(rate_hz);
                v.step_eta_s =
                    (rate_hz > 0.0).then(|| (v.step_total - v.step_samples) as f64 / rate_hz);
            }
        });
    }

    fn observe(&self, channels: &[String], volts: &[f64]) {
        self.0.update(|v| {
            if v.channels.len() != channels.len() {
                v.channels = channels
                    .iter()
                    .map(|name| ChannelLive {
                        name: name.clone(),
                        mean_v: 0.0,
                        sd_v: 0.0,
                        n: 0,
                        m2: 0.0,
                    })
                    .collect();
            }
            // Welford's running mean and variance.
            for (c, &x) in v.channels.iter_mut().zip(volts) {
                c.n += 1;
                let delta = x - c.mean_v;
                c.mean_v += delta / c.n as f64;
                c.m2 += delta * (x - c.mean_v);
                c.sd_v = if c.n > 1 {
                    (c.m2 / (c.n - 1) as f64).sqrt()
                } else {
                    0.0
                };
            }
        });
    }

    fn run_begun(&self, serial: &str, run_id: i64) {
        self.0.update(|v| {
            v.serial = Some(serial.to_owned());
            v.run_id = Some(run_id);
        });
    }

    fn finish(&self, message: &str) {
        self.0.update(|v| v.message = Some(message.to_owned()));
    }

    fn event_tap(&self) -> EventTap {
        let run = self.0.clone();
        EventTap::new(Arc::new(move |event: &RunEvent| {
            run.update(|v| {
                v.event_count += 1;
                v.events.push(event.clone());
                if v.events.len() > MAX_EVENTS {
                    v.events.remove(0);
                }
            });
        }))
    }
}
