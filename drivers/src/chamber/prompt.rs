//! [`PromptChamber`]: a manual chamber. The operator sets it and reads its reference probe.
//!
//! Generic over any `AsyncBufRead` (answers) and `AsyncWrite` (prompts), like
//! [`crate::rig::PromptRig`]; [`PromptChamber::stdio`] is the terminal. A dialogue:
//!
//! ```text
//!   chamber: Set the chamber to 85.00 °C, ramp 2.00 °C/min.
//!   chamber: Press Enter when the chamber is set to 85.00 °C at 2.00 °C/min (a + Enter aborts):
//!   operator: ⏎                                           → Ok(())
//!   chamber: Type the chamber's reference probe reading in °C (e.g. 24.8), then Enter
//!            (a + Enter aborts):
//!   operator: 8x5⏎
//!   chamber: "8x5" is not a number. Type the reading in °C (e.g. 24.8):
//!   operator: 850⏎
//!   chamber: 850 °C is not a plausible chamber reading (-90 … 200 °C). Type the reading in °C (e.g. 24.8):
//!   operator: 84.7⏎                                       → Ok(status, air_c 84.7)
//!   a + Enter                                             → Err(Aborted)
//!   end of input                                          → Err(Disconnected)
//! ```
//!
//! The probe's uncertainty, the chamber's limits, the plausible reading range and the hold
//! band are [`PromptChamberSettings`]. A manual chamber reports no alarm: the operator
//! aborts instead. The texts are quoted in `docs/chamber.md` §4.

use async_trait::async_trait;
use serde::Serialize;
use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncWrite, BufReader, Stdin, Stdout};

use super::{Chamber, ChamberLimits, ChamberState, ChamberStatus};
use crate::rig::Question;
use crate::{Error, ErrorKind, Result};

/// What a manual chamber is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PromptChamberSettings {
    /// The reference probe's standard uncertainty, °C (default 0.5).
    pub probe_u_c: f64,
    /// What the chamber accepts (default −70 … 180 °C, up to 5 °C/min).
    pub limits: ChamberLimits,
    /// The lowest reading the operator may type, °C (default −90).
    pub min_reading_c: f64,
    /// The highest reading the operator may type, °C (default 200).
    pub max_reading_c: f64,
    /// A reading within this of the setpoint is Holding, °C (default 1.0).
    pub hold_band_c: f64,
}

impl Default for PromptChamberSettings {
    fn default() -> Self {
        Self {
            probe_u_c: 0.5,
            limits: ChamberLimits {
                min_c: -70.0,
                max_c: 180.0,
                max_ramp_c_per_min: 5.0,
            },
            min_reading_c: -90.0,
            max_reading_c: 200.0,
            hold_band_c: 1.0,
        }
    }
}

fn setpoint_text(setpoint_c: f64, ramp_c_per_min: Option<f64>) -> (String, String) {
    match ramp_c_per_min {
        Some(r) => (
            format!("{setpoint_c:.2} °C, ramp {r:.2} °C/min"),
            format!("{setpoint_c:.2} °C at {r:.2} °C/min"),
        ),
        None => (
            format!("{setpoint_c:.2} °C, as fast as it can"),
            format!("{setpoint_c:.2} °C"),
        ),
    }
}

impl Question {
    /// Set a manual chamber to `setpoint_c` at `ramp_c_per_min` (°C, °C/min).
    pub fn chamber_setpoint(setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Self {
        let (instruction, condition) = setpoint_text(setpoint_c, ramp_c_per_min);
        Self {
            instruction: format!("Set the chamber to {instruction}."),
            condition: format!("the chamber is set to {condition}"),
        }
    }

    /// Stop a manual chamber (heating and cooling off).
    pub fn chamber_stop() -> Self {
        Self {
            instruction: "Stop the chamber (heating and cooling off).".to_owned(),
            condition: "the chamber is stopped".to_owned(),
        }
    }
}

/// The operator is asked to type a temperature: the words, and the check of what was
/// typed (the same on the terminal and in a browser panel).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TemperatureQuestion {
    /// What to type ("Type the chamber's reference probe reading in °C (e.g. 24.8)").
    pub instruction: String,
    /// The lowest plausible value, °C.
    pub min_c: f64,
    /// The highest plausible value, °C.
    pub max_c: f64,
}

impl TemperatureQuestion {
    /// The chamber's reference probe reading, plausible within the settings' range.
    pub fn reference_probe(settings: &PromptChamberSettings) -> Self {
        Self {
            instruction: "Type the chamber's reference probe reading in °C (e.g. 24.8)".to_owned(),
            min_c: settings.min_reading_c,
            max_c: settings.max_reading_c,
        }
    }

    /// What was typed as °C (a trailing `°C` or `C` allowed), or why not: the message
    /// names what was typed.
    pub fn parse(&self, typed: &str) -> std::result::Result<f64, String> {
        let text = typed.trim();
        let number = text
            .strip_suffix("°C")
            .or_else(|| text.strip_suffix(['C', 'c']))
            .unwrap_or(text)
            .trim();
        match number.parse::<f64>() {
            Ok(x) if x.is_finite() && (self.min_c..=self.max_c).contains(&x) => Ok(x),
            Ok(x) if x.is_finite() => Err(format!(
                "{x} °C is not a plausible chamber reading ({} … {} °C).",
                self.min_c, self.max_c
            )),
            _ if text.is_empty() => Err("Nothing was typed.".to_owned()),
            _ => Err(format!(
                "\"{}\" is not a number.",
                text.chars().take(40).collect::<String>().escape_default()
            )),
        }
    }
}

/// A manual chamber: prompts on `writer`, answers from `reader`.
#[derive(Debug)]
pub struct PromptChamber<R, W> {
    reader: R,
    writer: W,
    name: String,
    settings: PromptChamberSettings,
    // The setpoint and ramp last confirmed, while controlling.
    setpoint: Option<(f64, Option<f64>)>,
    last_setpoint_c: Option<f64>,
}

impl PromptChamber<BufReader<Stdin>, Stdout> {
    /// Prompts on stdout, answers from stdin.
    pub fn stdio(settings: PromptChamberSettings) -> Self {
        Self::new(
            BufReader::new(tokio::io::stdin()),
            tokio::io::stdout(),
            "prompt:stdin",
            settings,
        )
    }
}

impl<R, W> PromptChamber<R, W>
where
    R: AsyncBufRead + Unpin + Send,
    W: AsyncWrite + Unpin + Send,
{
    /// Prompts written to `writer`, answers read from `reader`; `name` for messages
    /// (`manual chamber (<name>)`).
    pub fn new(
        reader: R,
        writer: W,
        name: impl AsRef<str>,
        settings: PromptChamberSettings,
    ) -> Self {
        Self {
            reader,
            writer,
            name: format!("manual chamber ({})", name.as_ref()),
            settings,
            setpoint: None,
            last_setpoint_c: None,
        }
    }

    async fn say(&mut self, text: &str) -> Result<()> {
        crate::rig::prompt::say(&mut self.writer, &self.name, text).await
    }

    /// One typed line (trimmed); Aborted for `a`/`abort`, Disconnected at end of input.
    async fn answer(&mut self, waiting_for: &str) -> Result<String> {
        let mut line = String::new();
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
                    "{}: operator input closed while waiting for: {waiting_for}",
                    self.name
                ),
            ));
        }
        let text = line.trim().to_owned();
        if text.eq_ignore_ascii_case("a") || text.eq_ignore_ascii_case("abort") {
            return Err(Error::new(
                ErrorKind::Aborted,
                format!("{}: operator aborted at: {waiting_for}", self.name),
            ));
        }
        Ok(text)
    }

    async fn confirm(&mut self, q: &Question) -> Result<()> {
        self.say(&format!(
            "{}\nPress Enter when {} (a + Enter aborts): ",
            q.instruction, q.condition
        ))
        .await?;
        loop {
            if self.answer(&q.condition).await?.is_empty() {
                return Ok(());
            }
            self.say("Press Enter to confirm, or a + Enter to abort: ")
                .await?;
        }
    }

    /// Asks for the reference probe reading until a plausible number is typed.
    async fn reading(&mut self) -> Result<f64> {
        let q = TemperatureQuestion::reference_probe(&self.settings);
        self.say(&format!(
            "{}, then Enter (a + Enter aborts): ",
            q.instruction
        ))
        .await?;
        loop {
            let typed = self.answer("the reference probe reading").await?;
            match q.parse(&typed) {
                Ok(x) => return Ok(x),
                Err(why) => {
                    self.say(&format!("{why} Type the reading in °C (e.g. 24.8): "))
                        .await?
                }
            }
        }
    }
}

#[async_trait]
impl<R, W> Chamber for PromptChamber<R, W>
where
    R: AsyncBufRead + Unpin + Send,
    W: AsyncWrite + Unpin + Send,
{
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn limits(&self) -> ChamberLimits {
        self.settings.limits
    }

    async fn set_setpoint(&mut self, setpoint_c: f64, ramp_c_per_min: Option<f64>) -> Result<()> {
        self.settings
            .limits
            .check(&self.name, setpoint_c, ramp_c_per_min)?;
        self.confirm(&Question::chamber_setpoint(setpoint_c, ramp_c_per_min))
            .await?;
        self.setpoint = Some((setpoint_c, ramp_c_per_min));
        self.last_setpoint_c = Some(setpoint_c);
        Ok(())
    }

    async fn status(&mut self) -> Result<ChamberStatus> {
        let air_c = self.reading().await?;
        let (setpoint_c, ramp_c_per_min, state) = match self.setpoint {
            Some((sp, ramp)) => {
                let state = if (air_c - sp).abs() <= self.settings.hold_band_c {
                    ChamberState::Holding
                } else {
                    ChamberState::Ramping
                };
                (sp, ramp, state)
            }
            None => (
                self.last_setpoint_c.unwrap_or(air_c),
                None,
                ChamberState::Idle,
            ),
        };
        Ok(ChamberStatus {
            air_c,
            probe_u_c: self.settings.probe_u_c,
            setpoint_c,
            ramp_c_per_min,
            state,
            alarm: None,
        })
    }

    async fn stop(&mut self) -> Result<()> {
        self.confirm(&Question::chamber_stop()).await?;
        self.setpoint = None;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typed_readings_are_checked() {
        let q = TemperatureQuestion::reference_probe(&PromptChamberSettings::default());
        assert_eq!(q.parse(" 24.8 "), Ok(24.8));
        assert_eq!(q.parse("-40 °C"), Ok(-40.0));
        assert_eq!(q.parse("85C"), Ok(85.0));
        assert_eq!(q.parse("8x5"), Err("\"8x5\" is not a number.".to_owned()));
        assert!(
            q.parse("850")
                .unwrap_err()
                .contains("850 °C is not a plausible")
        );
        assert!(
            q.parse("nan")
                .unwrap_err()
                .contains("\"nan\" is not a number")
        );
        assert_eq!(q.parse(""), Err("Nothing was typed.".to_owned()));
    }
}
