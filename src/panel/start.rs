//! What a start request from the page may name, and the task that runs it.
//!
//! A board is one of: a board of a configuration the server was started with (its selector
//! as written there), a serial port (`serial:/dev/...`), a CAN bus (`can:slcan:...`,
//! `can:socketcan:...`), or `sim` — the simulated block, which identifies with the serial
//! entered (drawn from that serial as `strapcal calibrate --mock --serial SN` does). A
//! simulated block from a file (`mock:block=PATH`) is refused unless a configuration lists
//! it: the page does not name files on the server.

use std::sync::Arc;

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::mock::Pacing;
use strapcal_drivers::rig::{FirstAnswer, PromptRig, Rig};

use super::live::{LiveProgress, LiveRun, LiveState, unix_ms};
use super::prompt::PanelRig;
use super::{PanelError, PanelSettings};
use crate::config::Config;
use crate::selector::{BoardSelector, MockSource, MockTransport, seed_for_serial};
use crate::station::{self, Procedure, RunContext, boards};
use crate::storage::{RunStatus, Store};

/// A start request (`POST /api/panel/runs`, JSON or form fields of the same names).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRequest {
    /// `sim`, or a board selector (`serial:/dev/ttyUSB0`, `can:socketcan:can0`, or one of a
    /// configuration's boards).
    pub board: String,
    /// `channels`, `noise`, `accel`, `gyro` or `full`.
    pub procedure: String,
    /// The configuration's name (default: the first).
    #[serde(default)]
    pub config: Option<String>,
    /// `auto` (a simulated block moves itself; a real board has no rig) or `prompt`
    /// (operator prompts in the browser; the simulated block follows what is confirmed).
    #[serde(default)]
    pub rig: Option<String>,
    /// The serial typed or scanned from the block's label: a board identifying otherwise
    /// is not calibrated. Required for `sim` (it is the simulated block's serial).
    #[serde(default)]
    pub serial: Option<String>,
    /// A simulated block streams in real time (its sample rate) instead of as fast as the
    /// station reads.
    #[serde(default)]
    pub realtime: Option<bool>,
    /// The CSRF token of a form post (JSON posts send `X-CSRF-Token`).
    #[serde(default)]
    pub csrf: Option<String>,
}

/// A board the page offers.
#[derive(Debug, Clone, Serialize)]
pub struct BoardOption {
    /// What the request's `board` is.
    pub value: String,
    /// What the operator reads.
    pub label: String,
}

/// The boards of every configuration, the serial ports present, and the simulated block.
pub(super) fn board_options(configs: &[(String, Config)]) -> Vec<BoardOption> {
    let mut options = vec![BoardOption {
        value: "sim".into(),
        label: "Simulated block (the serial entered below)".into(),
    }];
    for (name, config) in configs {
        for board in &config.boards {
            options.push(BoardOption {
                value: board.to_string(),
                label: format!("{board} (configuration {name})"),
            });
        }
    }
    for port in strapcal_drivers::transport::serial_ports() {
        options.push(BoardOption {
            value: format!("serial:{port}"),
            label: format!("Serial port {port}"),
        });
    }
    options
}

/// A checked start request.
pub(super) struct Plan {
    pub selector: BoardSelector,
    pub procedure: Procedure,
    pub config_name: String,
    pub config: Config,
    pub prompt: bool,
    pub expected_serial: Option<SerialNumber>,
    pub pacing: Pacing,
}

impl Plan {
    pub fn rig_name(&self) -> String {
        if self.prompt { "prompt" } else { "auto" }.to_owned()
    }
}

fn invalid(message: String) -> PanelError {
    PanelError::Invalid(message)
}

/// Checks `request` against what the page may start.
pub(super) fn plan(request: &StartRequest, settings: &PanelSettings) -> Result<Plan, PanelError> {
    let procedure = Procedure::parse(request.procedure.trim()).ok_or_else(|| {
        invalid(format!(
            "procedure {:?}: expected channels, noise, accel, gyro or full",
            request.procedure
        ))
    })?;
    let (config_name, config) = match request.config.as_deref().filter(|c| !c.is_empty()) {
        None => settings.configs.first(),
        Some(name) => settings.configs.iter().find(|(n, _)| n == name),
    }
    .cloned()
    .ok_or_else(|| {
        invalid(format!(
            "configuration {:?} is not one of this station's ({})",
            request.config.as_deref().unwrap_or(""),
            settings
                .configs
                .iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    let expected_serial = match request.serial.as_deref().map(str::trim) {
        None | Some("") => None,
        Some(text) => {
            Some(SerialNumber::parse(text).map_err(|e| invalid(format!("serial {text:?}: {e}")))?)
        }
    };
    let prompt = match request.rig.as_deref().unwrap_or("auto") {
        "auto" | "" => false,
        "prompt" => true,
        other => {
            return Err(invalid(format!("rig {other:?}: expected auto or prompt")));
        }
    };
    let board = request.board.trim();
    let configured = settings
        .configs
        .iter()
        .flat_map(|(_, c)| &c.boards)
        .find(|b| b.to_string() == board)
        .cloned();
    let selector = match (board, configured) {
        (_, Some(selector)) => selector,
        ("sim", None) => {
            let serial = expected_serial.clone().ok_or_else(|| {
                invalid("the simulated block needs the serial it is to identify with".into())
            })?;
            BoardSelector::Mock {
                source: MockSource::Seed {
                    seed: seed_for_serial(&serial),
                    serial,
                },
                transport: MockTransport::Pty,
            }
        }
        (text, None) => {
            let selector = BoardSelector::parse(text)
                .map_err(|e| invalid(format!("board {text:?}: {e:#}")))?;
            match &selector {
                BoardSelector::Serial { path, .. } if !path.starts_with("/dev/") => {
                    return Err(invalid(format!(
                        "board {text:?}: a serial port is a device under /dev/"
                    )));
                }
                BoardSelector::Mock {
                    source: MockSource::Block(_),
                    ..
                } => {
                    return Err(invalid(format!(
                        "board {text:?}: a simulated block from a file must be listed in a \
                         configuration's boards"
                    )));
                }
                _ => selector,
            }
        }
    };
    let pacing = if request.realtime.unwrap_or(false) {
        Pacing::RealTime
    } else {
        Pacing::Simulated
    };
    Ok(Plan {
        selector,
        procedure,
        config_name,
        config,
        prompt,
        expected_serial,
        pacing,
    })
}

/// Opens the board of `plan` and calibrates it, filling `live` as it goes.
pub(super) async fn run(
    plan: Plan,
    live: Arc<LiveRun>,
    store: Store,
    terminal: bool,
    actor: String,
) {
    let lead: Option<Box<dyn Rig>> = plan.prompt.then(|| {
        let panel = PanelRig::new(live.clone());
        if terminal {
            Box::new(FirstAnswer::new(panel, PromptRig::stdio())) as Box<dyn Rig>
        } else {
            Box::new(panel)
        }
    });
    let progress = LiveProgress(live.clone());
    let opened = live
        .cancel
        .unless_cancelled(boards::open_with_lead(
            &plan.selector,
            &plan.config,
            plan.pacing,
            lead,
        ))
        .await;
    let mut opened = match opened {
        Some(Ok(opened)) => opened,
        Some(Err(e)) => {
            return end(
                &live,
                LiveState::Failed,
                format!("opening the board: {e:#}"),
            );
        }
        None => return end(&live, LiveState::Aborted, live.cancel.reason()),
    };
    let context = RunContext {
        operator: actor,
        procedure: plan.procedure,
        cancel: live.cancel.clone(),
        expected_serial: plan.expected_serial.clone(),
        ..RunContext::default()
    };
    let report = station::calibrate_with_rig(
        opened.board.as_mut(),
        opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
        &plan.config,
        &store,
        &context,
        &progress,
    )
    .await;
    drop(opened);
    match report {
        Ok(report) => {
            let state = match report.status {
                RunStatus::Passed => LiveState::Passed,
                RunStatus::Aborted | RunStatus::Interrupted => LiveState::Aborted,
                RunStatus::Failed | RunStatus::Running => LiveState::Failed,
            };
            let message = report.reason.unwrap_or_else(|| "passed".to_owned());
            live.update(|v| {
                v.serial = report.serial.as_ref().map(|s| s.to_string());
                v.run_id = report.run_id;
            });
            end(&live, state, message);
        }
        Err(e) => end(&live, LiveState::Failed, format!("station error: {e:#}")),
    }
}

fn end(live: &LiveRun, state: LiveState, message: String) {
    live.update(|v| {
        v.state = state;
        v.message = Some(message);
        v.ended_unix_ms = Some(unix_ms());
        v.prompt = None;
    });
}
