//! [`PromptRig`]: the operator is the rig. The station says which face goes up, which way a
//! horizontal axis points and which rate to set, then waits for Enter.
//!
//! Generic over any `AsyncBufRead` (answers) and `AsyncWrite` (prompts), so a test answers
//! through a `tokio::io::duplex` pipe; [`PromptRig::stdio`] is the terminal. A dialogue:
//!
//! ```text
//!   rig: Position the block: +X up, Y east (roll 0.0000°, pitch 90.0000°, yaw 0.0000°; ...).
//!   rig: Press Enter when the block rests with +X up, Y east (a + Enter aborts):
//!   operator: ⏎                        → Ok(())
//!   operator: a⏎                       → Err(Aborted "operator aborted at: ...")
//!   (end of input)                     → Err(Disconnected)
//!   anything else                      → the question is asked again
//! ```
//!
//! Confirmation is the settling: [`Rig::wait_settled`] returns at once. Angles are printed
//! to 0.0001° (the Euler angles are the exact position; tilted ones are not round numbers).
//! Every text it prints is quoted in `docs/rig.md` §2 "Operator prompts".

use async_trait::async_trait;
use tokio::io::{
    AsyncBufRead, AsyncBufReadExt, AsyncWrite, AsyncWriteExt, BufReader, Stdin, Stdout,
};

use serde::Serialize;

use super::{Orientation, RateCommand, Rig};
use crate::{Error, ErrorKind, Result};

/// Operator prompts over `reader` (answers) and `writer` (questions).
#[derive(Debug)]
pub struct PromptRig<R, W> {
    reader: R,
    writer: W,
    name: String,
    orientation: Option<Orientation>,
}

impl PromptRig<BufReader<Stdin>, Stdout> {
    /// Prompts on stdout, answers from stdin.
    pub fn stdio() -> Self {
        Self::new(
            BufReader::new(tokio::io::stdin()),
            tokio::io::stdout(),
            "prompt:stdin",
        )
    }
}

impl<R, W> PromptRig<R, W>
where
    R: AsyncBufRead + Unpin + Send,
    W: AsyncWrite + Unpin + Send,
{
    /// Prompts written to `writer`, answers read from `reader`; `name` for messages.
    pub fn new(reader: R, writer: W, name: impl Into<String>) -> Self {
        Self {
            reader,
            writer,
            name: name.into(),
            orientation: None,
        }
    }

    async fn say(&mut self, text: &str) -> Result<()> {
        say(&mut self.writer, &self.name, text).await
    }

    /// Asks `instruction`, then waits for Enter with `condition` in the question.
    async fn confirm(&mut self, instruction: &str, condition: &str) -> Result<()> {
        self.say(&format!(
            "{instruction}\nPress Enter when {condition} (a + Enter aborts): "
        ))
        .await?;
        let mut line = String::new();
        loop {
            line.clear();
            let n = self.reader.read_line(&mut line).await.map_err(|e| {
                Error::new(
                    ErrorKind::Disconnected,
                    format!("{}: reading the operator's answer: {e}", self.name),
                )
            })?;
            if n == 0 {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!(
                        "{}: operator input closed while waiting for: {condition}",
                        self.name
                    ),
                ));
            }
            match line.trim() {
                "" => return Ok(()),
                a if a.eq_ignore_ascii_case("a") || a.eq_ignore_ascii_case("abort") => {
                    return Err(Error::new(
                        ErrorKind::Aborted,
                        format!("{}: operator aborted at: {condition}", self.name),
                    ));
                }
                _ => {
                    self.say("Press Enter to confirm, or a + Enter to abort: ")
                        .await?
                }
            }
        }
    }
}

fn rate_text(command: &RateCommand) -> String {
    format!(
        "{:+.3} °/s about block {} ({:+.6} rad/s, + is right-handed about +{})",
        command.rate_rad_s.to_degrees(),
        command.axis.name(),
        command.rate_rad_s,
        command.axis.name()
    )
}

/// What an operator is asked to do, and the condition they confirm — the same words on
/// the terminal ([`PromptRig`]) and in the station's browser panel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Question {
    /// What to do ("Position the block: +X up, Y east (...)").
    pub instruction: String,
    /// What the operator confirms ("the block rests with +X up, Y east").
    pub condition: String,
}

impl Question {
    /// Put the block in `orientation` (Euler angles to 0.0001°).
    pub fn position(orientation: &Orientation) -> Self {
        let place = orientation.describe();
        let (roll, pitch, yaw) = orientation.euler_zyx_deg();
        Self {
            instruction: format!(
                "Position the block: {place} (roll {roll:.4}°, pitch {pitch:.4}°, yaw {yaw:.4}°; \
                 intrinsic Z-Y-X, block ← NED). Stop the table first if it turns."
            ),
            condition: format!("the block rests with {place}"),
        }
    }

    /// Set the table turning at `command` (refused when the rate is not finite).
    pub fn rate(command: &RateCommand) -> Result<Self> {
        let command = RateCommand::new(command.axis, command.rate_rad_s)?;
        let rate = rate_text(&command);
        Ok(Self {
            instruction: format!("Set the table turning at {rate}."),
            condition: format!("the table turns steadily at {rate}"),
        })
    }

    /// Stop the table, holding `orientation` if known.
    pub fn stop(orientation: Option<&Orientation>) -> Self {
        let hold = orientation
            .map(|o| format!(" with {}", o.describe()))
            .unwrap_or_default();
        Self {
            instruction: "Stop the table.".to_owned(),
            condition: format!("the table has stopped and the block rests{hold}"),
        }
    }
}

#[async_trait]
impl<R, W> Rig for PromptRig<R, W>
where
    R: AsyncBufRead + Unpin + Send,
    W: AsyncWrite + Unpin + Send,
{
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        let q = Question::position(orientation);
        self.confirm(&q.instruction, &q.condition).await?;
        self.orientation = Some(*orientation);
        Ok(())
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        let q = Question::rate(command)?;
        self.confirm(&q.instruction, &q.condition).await
    }

    async fn stop(&mut self) -> Result<()> {
        let q = Question::stop(self.orientation.as_ref());
        self.confirm(&q.instruction, &q.condition).await
    }

    async fn wait_settled(&mut self) -> Result<()> {
        Ok(())
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

/// Writes an operator prompt `text` to `writer`; a writer that is gone is `Disconnected`,
/// naming `name` (the prompt rig, the manual chamber).
pub(crate) async fn say<W: AsyncWrite + Unpin>(
    writer: &mut W,
    name: &str,
    text: &str,
) -> Result<()> {
    let write = async {
        writer.write_all(text.as_bytes()).await?;
        writer.flush().await
    };
    write.await.map_err(|e| {
        Error::new(
            ErrorKind::Disconnected,
            format!("{name}: cannot write the operator prompt: {e}"),
        )
    })
}
