//! The flags of every subcommand (clap derive): what `strapcal --help` shows.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::{Parser, Subcommand, ValueEnum};

use crate::selector::{ChamberChoice, MockTransport, RigChoice};

fn parse_rig(text: &str) -> Result<RigChoice, String> {
    RigChoice::parse(text).map_err(|e| format!("{e:#}"))
}

fn parse_chamber(text: &str) -> Result<ChamberChoice, String> {
    ChamberChoice::parse(text).map_err(|e| format!("{e:#}"))
}

/// strapcal: calibration station for strapdown inertial sensor blocks.
#[derive(Debug, Parser)]
#[command(version, about)]
pub struct Cli {
    /// Log filter (tracing env-filter syntax), e.g. `info` or `strapcal=debug`.
    #[arg(long, global = true, default_value = "warn")]
    pub log: String,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// A table for people.
    Table,
    /// JSON for programs.
    Json,
}

/// Subcommands.
// Parsed once per process: the size of the calibrate flags does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Calibrate one or more blocks and store the results.
    Calibrate(CalibrateArgs),
    /// Print the current coefficient set of a block.
    Coefficients {
        /// Block serial number.
        serial: String,
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Json)]
        format: Format,
    },
    /// Print a block's parameters at a temperature, with their uncertainties, from its
    /// current thermal set (procedure `thermal`).
    Compensate {
        /// Block serial number.
        serial: String,
        /// The temperature, °C (as the block's calibrated temperature sensors read it).
        #[arg(long, allow_negative_numbers = true)]
        temperature: f64,
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
    /// Write a block's calibrated model as its NVM image (docs/nvm.md) for production, or
    /// decode an image file (`strapcal nvm decode FILE`).
    Nvm(crate::cli::nvm::NvmArgs),
    /// Print the run history of a block, newest first.
    History {
        /// Block serial number.
        serial: String,
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Table)]
        format: Format,
    },
    /// Serve the web page and the HTTP API.
    Serve {
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
        /// Address to listen on. A non-loopback address needs a user or a token in the
        /// database (`strapcal user add`, `strapcal token create`).
        #[arg(long, default_value = "127.0.0.1:8080")]
        listen: SocketAddr,
        /// Station configuration (TOML) whose `[http]` section applies; defaults otherwise.
        /// The operator panel offers it (as `station`, the default) and the built-in one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Ask the panel's operator prompts on this terminal too (stdin/stdout): the first
        /// answer, here or in a browser, wins.
        #[arg(long)]
        terminal_prompts: bool,
    },
    /// Manage the users who log in to the web pages (argon2id passwords, roles).
    User {
        /// What to do.
        #[command(subcommand)]
        what: crate::cli::users::UserCommand,
    },
    /// Manage the API tokens of machines (`Authorization: Bearer …`).
    Token {
        /// What to do.
        #[command(subcommand)]
        what: crate::cli::users::TokenCommand,
    },
    /// Serve a simulated block on a pseudo-terminal until stopped (Ctrl-C).
    MockBoard {
        /// Serve the board on a pseudo-terminal (as a serial port), with its positioner and
        /// chamber on two more; prints `board: PATH`, `positioner: PATH`, `chamber: PATH`.
        #[arg(
            long,
            required_unless_present = "can_slcan_pty",
            conflicts_with = "can_slcan_pty"
        )]
        pty: bool,
        /// Serve the CANopen mapping behind a simulated slcan USB-CAN adapter on a
        /// pseudo-terminal (reach it with `calibrate --can slcan:PATH`).
        #[arg(long)]
        can_slcan_pty: bool,
        /// CANopen node id of the simulated block (with --can-slcan-pty).
        #[arg(long, default_value_t = 1, requires = "can_slcan_pty")]
        node_id: u8,
        /// Serial number of the simulated block (its parameters are drawn from it).
        #[arg(long)]
        serial: Option<String>,
        /// Block description file instead of a seeded draw.
        #[arg(long, conflicts_with_all = ["serial", "seed"])]
        block: Option<PathBuf>,
        /// Seed of the draw (default: derived from the serial number).
        #[arg(long)]
        seed: Option<u64>,
        /// Stream at the configured rate in wall time instead of as fast as read.
        #[arg(long)]
        realtime: bool,
        /// Start streaming (1 kHz, every channel, inputs on the reference), as a host that
        /// vanished mid-run leaves a board.
        #[arg(long)]
        already_streaming: bool,
        /// Station configuration whose site (`[sensors]` latitude, gravity) and probe
        /// uncertainty the simulated positioner and chamber use; the built-in one otherwise.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Fit the accelerometer or gyro model to recorded sensor segments (CSV, see
    /// docs/sensor-csv.md).
    Fit {
        /// Which triad.
        #[command(subcommand)]
        what: crate::cli::fit::FitCommand,
    },
    /// Developer tools: building test databases.
    Dev {
        /// Which tool.
        #[command(subcommand)]
        what: DevCommand,
    },
    /// Print the default station configuration as TOML.
    DefaultConfig,
    /// Print a stored noise run's IEEE 952 terms per channel, in volts and in sensor units
    /// (°/√h, °/h, m/s/√h, µg, …) through the device's current sensor sets.
    Noise(crate::cli::noise::NoiseArgs),
    /// Export a stored run's data.
    Export {
        /// The run.
        run_id: i64,
        /// Write the run's recorded samples here as CSV: a run with sensor segments in the
        /// sensor CSV of docs/sensor-csv.md (input of `strapcal fit`), a noise run as its
        /// raw recording (header row, one column per channel, one row per sample, volts).
        #[arg(long, required_unless_present = "curve")]
        samples: Option<PathBuf>,
        /// Write a noise run's stored Allan curves and terms here as CSV (the format of
        /// `strapcal allan`).
        #[arg(long)]
        curve: Option<PathBuf>,
        /// Database file.
        #[arg(long, default_value = "strapcal.db")]
        db: PathBuf,
    },
    /// Allan deviation and IEEE 952 noise terms of a recording (CSV: header row, one
    /// column per channel, one row per sample).
    Allan {
        /// The file has no header row: the columns are named by their 1-based index ("1",
        /// "2", …; `--column 2`). Without it a header is required.
        #[arg(long)]
        no_header: bool,
        /// The recording.
        #[arg(long)]
        input: PathBuf,
        /// Sample rate, Hz.
        #[arg(long, allow_negative_numbers = true)]
        rate: f64,
        /// Only this column.
        #[arg(long)]
        column: Option<String>,
        /// Unit of the samples, used in the terms' units (N in UNIT/√Hz, …).
        #[arg(long, default_value = "V")]
        unit: String,
        /// Output format.
        #[arg(long, value_enum, default_value_t = AllanFormat::Csv)]
        format: AllanFormat,
    },
}

/// `strapcal dev` tools.
#[derive(Debug, Subcommand)]
pub enum DevCommand {
    /// Build a production-size database: a channel run and a `full` run of the simulated
    /// block SIM-0000000 are stored for real, then copied by SQL for devices SIM-0000001 …
    /// (docs/http.md, "Benchmark and production-size database").
    Populate(PopulateArgs),
}

/// `strapcal dev populate` flags.
#[derive(Debug, clap::Args)]
pub struct PopulateArgs {
    /// Database file (created if missing).
    #[arg(long)]
    pub db: PathBuf,
    /// Devices to add (serials SIM-0000001 …, 7 digits, so that serial order is creation
    /// order).
    #[arg(long)]
    pub devices: u64,
    /// Mean runs per device, ≥ 1: a fractional K gives each device ⌊K⌋ or ⌊K⌋ + 1 runs (1.5:
    /// half the devices have two).
    #[arg(long, default_value_t = 1.0)]
    pub runs_per_device: f64,
    /// Every M-th device's last run is a copy of the `full` run (channel, accelerometer and
    /// gyro sets, ~25 kB of estimates); 0: channel runs only.
    #[arg(long, default_value_t = 50)]
    pub full_every: u64,
    /// Seed of the run counts and the gaps between runs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Devices per transaction.
    #[arg(long, default_value_t = crate::storage::DEFAULT_BATCH_DEVICES)]
    pub batch: u64,
    /// Add to a database that already has devices (numbering after its last SIM-NNNNNNN).
    #[arg(long)]
    pub append: bool,
}

/// Output format of `strapcal allan`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AllanFormat {
    /// Curve rows then term rows, per column.
    Csv,
    /// One object per column.
    Json,
}

/// `strapcal calibrate --procedure`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProcedureArg {
    /// The two-stage channel calibration.
    Channels,
    /// Noise characterization (Allan deviation, IEEE 952 terms; `[noise]` in the config).
    Noise,
    /// Accelerometer calibration from static positions (`[sensors]`; needs a rig and a
    /// current channel set).
    Accel,
    /// Gyro calibration from static positions and table rates (`[sensors]`).
    Gyro,
    /// Channels, then accelerometers and gyros.
    Full,
    /// Channels, accelerometers and gyros at every `[thermal]` setpoint of a temperature
    /// chamber, then each parameter as a polynomial in temperature (needs a rig and a
    /// chamber, docs/thermal.md).
    Thermal,
    /// The block's compensated outputs against `[acceptance]` at points no fit used (needs a
    /// rig and a protocol v2 block with a model; a fresh `--mock` block is flashed with the
    /// current model first; docs/acceptance.md).
    Acceptance,
}

/// `strapcal calibrate` flags.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// What to run.
    #[arg(long, value_enum, default_value_t = ProcedureArg::Channels)]
    pub procedure: ProcedureArg,
    /// What moves the block for accel/gyro/full: auto (a simulated block's simulated rig),
    /// sim, sim-positioner (the simulated positioner over a pty), prompt (operator prompts on
    /// the terminal), serial:PATH[@BAUD] (a motorized positioner, docs/rig.md).
    #[arg(long, default_value = "auto", value_parser = parse_rig)]
    pub rig: RigChoice,
    /// What holds the block at temperature for thermal: auto (a simulated block's simulated
    /// chamber), sim, sim-serial (the simulated chamber over a pty), prompt (a manual
    /// chamber, the operator types the probe's reading), serial:PATH[@BAUD] (a chamber
    /// controller, docs/chamber.md).
    #[arg(long, default_value = "auto", value_parser = parse_chamber)]
    pub chamber: ChamberChoice,
    /// Calibrate a simulated block.
    #[arg(long, conflicts_with = "port")]
    pub mock: bool,
    /// How to reach the simulated block.
    #[arg(long, value_enum, default_value_t = MockTransport::Pty, requires = "mock")]
    pub mock_transport: MockTransport,
    /// Number of simulated blocks to calibrate concurrently (serials SIM-0001…).
    #[arg(long, default_value_t = 1, requires = "mock", conflicts_with_all = ["serial", "block"])]
    pub count: usize,
    /// Serial number of the simulated block (its parameters are drawn from it).
    #[arg(long, requires = "mock")]
    pub serial: Option<String>,
    /// Seed of the simulated block's draw (default: derived from the serial number).
    #[arg(long, requires = "mock")]
    pub seed: Option<u64>,
    /// Simulated block description file.
    #[arg(long, requires = "mock", conflicts_with_all = ["serial", "seed"])]
    pub block: Option<PathBuf>,
    /// A block on this serial port.
    #[arg(long, conflicts_with = "can")]
    pub port: Option<String>,
    /// A block on a CAN bus, through CANopen: `slcan:/dev/ttyACM0[@BITRATE]` or
    /// `socketcan:can0`.
    #[arg(long, conflicts_with = "mock")]
    pub can: Option<String>,
    /// CANopen node id of the block on --can (default from the configuration: 1).
    #[arg(long, requires = "can")]
    pub node_id: Option<u8>,
    /// Baud rate of --port (default from the configuration: 921600).
    #[arg(long, requires = "port")]
    pub baud: Option<u32>,
    /// Station configuration file (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Database file.
    #[arg(long, default_value = "strapcal.db")]
    pub db: PathBuf,
    /// Operator name stored with the run (default from the configuration).
    #[arg(long)]
    pub operator: Option<String>,
    /// Mock only: write `[{"coefficient", "estimate", "truth", "u"}]` for every coefficient.
    #[arg(long, requires = "mock")]
    pub truth_out: Option<PathBuf>,
    /// Mock on a pty only: stream at the configured sample rate in wall time (a 1000 Hz
    /// calibration then takes as long as on hardware) instead of simulated time.
    #[arg(long, requires = "mock")]
    pub realtime: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}
