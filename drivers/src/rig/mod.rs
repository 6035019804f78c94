//! The [`Rig`] trait: how the sensor block gets to each calibration position or table rate.
//!
//! Sensor-level calibration (issue 4) needs the block in known orientations (gravity as the
//! reference) and turning at known rates. Three implementations:
//! - [`PromptRig`]: tells the operator which face goes up / which rate to set and waits for
//!   confirmation (any `AsyncBufRead` + `AsyncWrite`, stdin/stdout by default);
//! - [`SerialRig`]: a motorized positioner / rate table over a serial port, line-based ASCII
//!   protocol (`docs/rig.md`);
//! - [`SimRig`]: drives the simulated block's motion state directly;
//! - [`Tandem`]: two rigs in step (an operator prompt leading the simulated block);
//! - [`FirstAnswer`]: two rigs asked at once, the first answer wins (terminal and browser
//!   prompts).
//!
//! # Frames and units
//!
//! Same conventions as `procedures::sensor`: NED (north, east, down) and the block frame
//! (the block's X, Y, Z, right-handed). An [`Orientation`] is the rotation C_b←n
//! (`c_block_from_ned`: NED components in, block components out), an
//! `nalgebra::Rotation3<f64>` — the very type `procedures::sensor::positions` produces, so
//! `Orientation::from_c_block_from_ned(p)` takes a procedures position as it is, and a
//! `RateSegment { table_rate_block_rad_per_s, gravity_dir_block }` maps to
//! `Orientation::from_gravity_dir_block(gravity_dir_block, heading)` followed by
//! [`RateCommand::from_rate_vector_block_rad_s`]`(table_rate_block_rad_per_s)`.
//!
//! The simulated block rests level, Z up, X north: [`Orientation::z_up_x_north`], i.e.
//! C_b←n = diag(1, −1, −1) (roll 180°, pitch 0°, yaw 0°).

mod orientation;
pub(crate) mod prompt;
mod race;
pub(crate) mod serial;
mod sim;
mod tandem;

use async_trait::async_trait;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub use orientation::Orientation;
pub use prompt::{PromptRig, Question};
pub use race::FirstAnswer;
pub use serial::{RigStatus, SerialRig, SerialRigSettings, open_serial_rig};
pub use sim::SimRig;
pub use tandem::Tandem;

use crate::{Error, ErrorKind, Result};

/// An axis of the block frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlockAxis {
    /// The block's X axis.
    X,
    /// The block's Y axis.
    Y,
    /// The block's Z axis.
    Z,
}

impl BlockAxis {
    /// All three, in block-frame order.
    pub const ALL: [BlockAxis; 3] = [BlockAxis::X, BlockAxis::Y, BlockAxis::Z];

    /// 0, 1, 2 for X, Y, Z.
    pub fn index(self) -> usize {
        match self {
            BlockAxis::X => 0,
            BlockAxis::Y => 1,
            BlockAxis::Z => 2,
        }
    }

    /// The unit vector along the axis, block frame.
    pub fn unit(self) -> Vector3<f64> {
        Vector3::ith(self.index(), 1.0)
    }

    /// "X", "Y" or "Z" (the wire spelling of `docs/rig.md`).
    pub fn name(self) -> &'static str {
        match self {
            BlockAxis::X => "X",
            BlockAxis::Y => "Y",
            BlockAxis::Z => "Z",
        }
    }

    /// Parses "X", "Y", "Z" (either case).
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "X" | "x" => Some(BlockAxis::X),
            "Y" | "y" => Some(BlockAxis::Y),
            "Z" | "z" => Some(BlockAxis::Z),
            _ => None,
        }
    }
}

/// A table rate: turn about block axis `axis` at `rate_rad_s` (right-handed about +axis,
/// relative to the Earth). The table axis should be vertical (`move_to` an orientation with
/// that axis up or down first), as `procedures::sensor::gyro` assumes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateCommand {
    /// The block axis the table turns about.
    pub axis: BlockAxis,
    /// Rate, rad/s, sign by the right-hand rule about +axis.
    pub rate_rad_s: f64,
}

impl RateCommand {
    /// A command, checked: the rate must be finite.
    pub fn new(axis: BlockAxis, rate_rad_s: f64) -> Result<Self> {
        if !rate_rad_s.is_finite() {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "rate about {} must be finite, got {rate_rad_s}",
                    axis.name()
                ),
            ));
        }
        Ok(Self { axis, rate_rad_s })
    }

    /// The rate vector in the block frame, rad/s (`RateSegment::table_rate_block_rad_per_s`).
    pub fn rate_vector_block_rad_s(&self) -> Vector3<f64> {
        self.axis.unit() * self.rate_rad_s
    }

    /// The command for a block-frame rate vector along one block axis (a procedures
    /// `RateSegment::table_rate_block_rad_per_s`); other components must be below 1e-9 of
    /// its magnitude. Errors name the vector.
    pub fn from_rate_vector_block_rad_s(rate: &Vector3<f64>) -> Result<Self> {
        let bad = |why: &str| {
            Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "table rate ({:e}, {:e}, {:e}) rad/s {why}",
                    rate.x, rate.y, rate.z
                ),
            ))
        };
        if !rate.iter().all(|x| x.is_finite()) {
            return bad("is not finite");
        }
        let i = rate.iamax();
        let magnitude = rate[i].abs();
        if (0..3).any(|j| j != i && rate[j].abs() > 1e-9 * magnitude) {
            return bad("is not along one block axis");
        }
        Self::new(BlockAxis::ALL[i], rate[i])
    }
}

/// A device that positions the block and turns it at known rates.
///
/// The contract, for every implementation:
///
/// ```text
///   move_to(o)       the table stops (if turning) and starts moving to o; returns when the
///                    command is accepted (a prompt rig: when the operator confirmed)
///   set_rate(r)      the table starts turning about r.axis at r.rate_rad_s, in the current
///                    orientation; returns when accepted
///   stop()           the table stops turning and holds its orientation; returns when it
///                    has stopped (a serial rig: STOP then WAIT; a prompt rig: confirmed)
///   wait_settled()   returns when the last move or rate change is complete (static at the
///                    target, or turning steadily at the rate); Timeout if it does not
/// ```
///
/// Errors: [`ErrorKind::Timeout`] (no answer, not settled in time), [`ErrorKind::Nack`]
/// (the rig refused: out of range, motor fault), [`ErrorKind::Protocol`] (a reply that does
/// not follow `docs/rig.md`), [`ErrorKind::Disconnected`], [`ErrorKind::Aborted`] (the
/// operator aborted). Messages name the command.
#[async_trait]
pub trait Rig: Send {
    /// Starts moving to `orientation` (stops any rotation first).
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()>;
    /// Starts turning at `command` in the current orientation.
    async fn set_rate(&mut self, command: &RateCommand) -> Result<()>;
    /// Stops turning, holding the orientation; returns once the table has stopped.
    async fn stop(&mut self) -> Result<()>;
    /// Waits until the last command is complete.
    async fn wait_settled(&mut self) -> Result<()>;
    /// Where the rig is, for messages (`prompt:stdin`, `serial:/dev/ttyUSB1`, `sim`).
    fn describe(&self) -> String;

    /// [`Rig::move_to`] then [`Rig::wait_settled`]: the block rests at `orientation`.
    async fn position(&mut self, orientation: &Orientation) -> Result<()> {
        self.move_to(orientation).await?;
        self.wait_settled().await
    }

    /// [`Rig::set_rate`] then [`Rig::wait_settled`]: the block turns steadily at `command`.
    async fn rotate(&mut self, command: &RateCommand) -> Result<()> {
        self.set_rate(command).await?;
        self.wait_settled().await
    }
}

/// A boxed rig is a rig (so that rigs chosen at run time can be combined: [`Tandem`],
/// [`FirstAnswer`]).
#[async_trait]
impl<R: Rig + ?Sized> Rig for Box<R> {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        (**self).move_to(orientation).await
    }
    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        (**self).set_rate(command).await
    }
    async fn stop(&mut self) -> Result<()> {
        (**self).stop().await
    }
    async fn wait_settled(&mut self) -> Result<()> {
        (**self).wait_settled().await
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_vectors_map_to_commands_and_back() {
        let c = RateCommand::from_rate_vector_block_rad_s(&Vector3::new(0.0, -0.5, 0.0)).unwrap();
        assert_eq!(c, RateCommand::new(BlockAxis::Y, -0.5).unwrap());
        assert_eq!(c.rate_vector_block_rad_s(), Vector3::new(0.0, -0.5, 0.0));
        let err =
            RateCommand::from_rate_vector_block_rad_s(&Vector3::new(0.1, 0.1, 0.0)).unwrap_err();
        assert!(err.to_string().contains("one block axis"), "{err}");
        assert!(RateCommand::new(BlockAxis::Z, f64::NAN).is_err());
        assert_eq!(BlockAxis::parse("z"), Some(BlockAxis::Z));
        assert_eq!(BlockAxis::parse("W"), None);
    }

    #[test]
    fn every_rig_is_usable_as_a_trait_object() {
        fn boxed<R: Rig + 'static>(rig: R) -> Box<dyn Rig> {
            Box::new(rig)
        }
        let _ = boxed(SimRig::new(crate::mock::MotionSite {
            latitude_deg: 55.0,
            local_g_mps2: 9.81,
        }));
        let _ = boxed(PromptRig::new(
            tokio::io::BufReader::new(tokio::io::empty()),
            tokio::io::sink(),
            "prompt:test",
        ));
        let (stream, _other) = tokio::io::duplex(64);
        let _ = boxed(SerialRig::new(stream, "pipe", SerialRigSettings::default()));
        // The stdio prompt rig is Send as well (it lives in a station task).
        fn is_rig<R: Rig>() {}
        is_rig::<PromptRig<tokio::io::BufReader<tokio::io::Stdin>, tokio::io::Stdout>>();
    }
}
