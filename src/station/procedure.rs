//! What a run does and who runs it: the [`Procedure`], the [`RunContext`] stored with every
//! run, and the [`Fixtures`] a procedure may need besides the board (a rig, a chamber).

use strapcal_drivers::SerialNumber;
use strapcal_drivers::chamber::Chamber;
use strapcal_drivers::rig::Rig;

use super::cancel::Cancel;
use super::sensor_run::SensorScope;

/// What moves the block and what surrounds it: the rig (sensor procedures) and the
/// temperature chamber (procedure `thermal`).
#[derive(Default)]
pub struct Fixtures<'a> {
    /// Moves the block to positions and rates.
    pub rig: Option<&'a mut dyn Rig>,
    /// Holds the block at temperatures.
    pub chamber: Option<&'a mut dyn Chamber>,
}

/// Which procedure a run carries out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Procedure {
    /// The two-stage channel calibration (makes a coefficient set).
    #[default]
    Channels,
    /// Noise characterization: Allan analysis of one recording (no coefficients).
    Noise,
    /// Accelerometer calibration (static positions; needs a current channel set).
    Accel,
    /// Gyro calibration (static positions and table rates; needs a current channel set).
    Gyro,
    /// Channels, then accelerometers and gyros from one set of steps.
    Full,
    /// Channels, accelerometers and gyros at every chamber setpoint, then each parameter as
    /// a polynomial in temperature (needs a rig and a chamber).
    Thermal,
    /// The compensated block against the product specification at points no fit used
    /// (needs a rig and a protocol v2 board with a model; docs/acceptance.md).
    Acceptance,
}

impl Procedure {
    /// The name stored with the run.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Channels => "channels",
            Self::Noise => "noise",
            Self::Accel => "accel",
            Self::Gyro => "gyro",
            Self::Full => "full",
            Self::Thermal => "thermal",
            Self::Acceptance => "acceptance",
        }
    }

    /// Parses a procedure name (`channels`, `noise`, `accel`, `gyro`, `full`, `thermal`, `acceptance`).
    pub fn parse(text: &str) -> Option<Self> {
        [
            Self::Channels,
            Self::Noise,
            Self::Accel,
            Self::Gyro,
            Self::Full,
            Self::Thermal,
            Self::Acceptance,
        ]
        .into_iter()
        .find(|p| p.as_str() == text)
    }

    pub(super) fn sensor_scope(self) -> Option<SensorScope> {
        match self {
            Self::Accel => Some(SensorScope::Accelerometers),
            Self::Gyro => Some(SensorScope::Gyros),
            Self::Full => Some(SensorScope::Both),
            Self::Channels | Self::Noise | Self::Thermal | Self::Acceptance => None,
        }
    }
}

/// Who runs the station and what, stored with every run.
#[derive(Debug, Clone)]
pub struct RunContext {
    /// Operator name.
    pub operator: String,
    /// strapcal version.
    pub software_version: String,
    /// The procedure to run.
    pub procedure: Procedure,
    /// Stops every run of this station when cancelled (SIGINT / SIGTERM in the CLI).
    pub cancel: Cancel,
    /// The serial the operator typed or scanned: a board that identifies otherwise is not
    /// calibrated (nothing is stored). Compared ignoring ASCII case, as serials are looked
    /// up.
    pub expected_serial: Option<SerialNumber>,
    /// Procedure `acceptance` only: write the device's current model into the block first,
    /// as a production line flashes a fresh block (`calibrate --mock --procedure
    /// acceptance`: a fresh simulated block has an empty NVM).
    pub flash_model: bool,
}

impl Default for RunContext {
    fn default() -> Self {
        Self {
            operator: "operator".into(),
            software_version: crate::SOFTWARE_VERSION.into(),
            procedure: Procedure::Channels,
            cancel: Cancel::new(),
            expected_serial: None,
            flash_model: false,
        }
    }
}
