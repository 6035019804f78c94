//! Station configuration: the TOML file an operator edits, validated into [`Config`].
//!
//! Every field has a default that suits the simulated block, so an empty file is valid;
//! unknown keys are errors (a typo must not silently fall back to a default). The format is
//! documented in `docs/configuration.md`, with an example in `examples/station.toml`.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use strapcal_drivers::transport::{LinkSettings, SerialSettings};
use strapcal_procedures::plan::CyclePlanConfig;
use strapcal_procedures::verify::VerificationLimits;
use strapcal_procedures::{OutlierRule, Reference};

use crate::selector::BoardSelector;

mod acceptance;
mod can;
mod http;
mod lease;
mod noise;
mod sensors;
mod thermal;

pub use acceptance::AcceptanceConfig;
pub use can::CanConfig;
pub use http::HttpConfig;
pub use lease::LeaseConfig;
pub use noise::{NoiseConfig, NoiseInput};
pub use sensors::{AccelModelChoice, GSensitivityChoice, SensorLimitsConfig, SensorsConfig};
pub use thermal::{
    ACCEL_OPERATING_C, GYRO_OPERATING_C, OrderCriterion, ThermalConfig, ThermalMethod,
};

/// The station configuration as written in TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StationConfig {
    /// Identifies this station in every stored run.
    pub station_id: String,
    /// Operator name stored with every run (`--operator` overrides).
    pub operator: String,
    /// The reference voltage standard, from its calibration certificate.
    pub reference: ReferenceConfig,
    /// Serial link timing.
    pub link: LinkConfig,
    /// The two-stage channel calibration.
    pub channels: ChannelConfig,
    /// Acceptance limits of the verification pass.
    pub verification: VerificationConfig,
    /// The noise characterization procedure (`--procedure noise`).
    pub noise: NoiseConfig,
    /// CANopen settings for blocks on a CAN bus.
    pub can: CanConfig,
    /// The sensor-level procedures (`--procedure accel|gyro|full`).
    pub sensors: SensorsConfig,
    /// The thermal calibration (`--procedure thermal`).
    pub thermal: ThermalConfig,
    /// Run leases: heartbeat interval and expiry.
    pub lease: LeaseConfig,
    /// The HTTP server (`strapcal serve`).
    pub http: HttpConfig,
    /// The acceptance of a compensated block (`--procedure acceptance`).
    pub acceptance: AcceptanceConfig,
    /// Boards to calibrate concurrently, as selectors (`mock:seed=7`, `serial:/dev/ttyUSB0`).
    pub boards: Vec<String>,
}

/// The reference voltage standard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// Instrument description (make, model, serial).
    pub instrument: String,
    /// Certificate number.
    pub certificate: String,
    /// Certified value U_ref, V.
    pub value_v: f64,
    /// Standard uncertainty of U_ref from the certificate (k = 1), V.
    pub u_v: f64,
    /// A channel whose gain differs from 1 by more than this (relative) means the reference
    /// is out of tolerance or not connected.
    pub gain_tolerance: f64,
}

/// Serial link settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Baud rate (8N1).
    pub baud: u32,
    /// How long to wait for the answer to a request, ms.
    pub answer_timeout_ms: u64,
    /// How long to wait for the next sample while streaming, ms.
    pub sample_timeout_ms: u64,
    /// How many times an unanswered request is repeated.
    pub retries: u32,
}

/// The channel calibration procedure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelConfig {
    /// Sample rate, Hz.
    pub sample_rate_hz: u32,
    /// Channels to calibrate by name; empty = all channels of the board.
    pub channels: Vec<String>,
    /// Samples discarded after every input switch.
    pub settle_samples: usize,
    /// Samples per cycle, M.
    pub samples_per_cycle: usize,
    /// Stages (zero + full scale), K.
    pub stages: usize,
    /// Cycles of the pilot that measures the noise before N is chosen.
    pub pilot_cycles: usize,
    /// Target standard uncertainty of every offset after all stages, V.
    pub target_offset_u_v: f64,
    /// Lower bound of N.
    pub min_cycles: usize,
    /// Upper bound of N.
    pub max_cycles: usize,
    /// Robust outlier threshold for stage rejection (scaled deviations from the median).
    pub outlier_threshold: f64,
    /// Largest fraction of samples the link may lose in one acquisition before it fails.
    pub max_lost_fraction: f64,
    /// Length of an Allan pilot on the zero input, s (0 = off). When on, M and N come from
    /// the Allan deviation (`procedures::allan::plan_from_allan`) instead of the white-noise
    /// pilot: M is cut to the Allan minimum and N covers the drift.
    pub allan_pilot_s: f64,
}

/// Verification limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VerificationConfig {
    /// Largest corrected zero reading accepted, ± V.
    pub zero_limit_v: f64,
    /// Largest corrected reference reading error accepted, ± V.
    pub reference_limit_v: f64,
    /// Coverage factor of the guard band (ILAC-G8 decision rule).
    pub coverage_k: f64,
    /// Cycles of each verification measurement (0 = same N as the calibration).
    pub cycles: usize,
}

impl Default for StationConfig {
    fn default() -> Self {
        Self {
            station_id: "strapcal-station".into(),
            operator: "operator".into(),
            reference: ReferenceConfig::default(),
            link: LinkConfig::default(),
            channels: ChannelConfig::default(),
            verification: VerificationConfig::default(),
            noise: NoiseConfig::default(),
            can: CanConfig::default(),
            sensors: SensorsConfig::default(),
            thermal: ThermalConfig::default(),
            lease: LeaseConfig::default(),
            http: HttpConfig::default(),
            acceptance: AcceptanceConfig::default(),
            boards: Vec::new(),
        }
    }
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self {
            instrument: "10 V DC reference standard (simulated)".into(),
            certificate: "SIM-CERT-0001".into(),
            value_v: 10.0,
            u_v: 20e-6,
            gain_tolerance: 0.01,
        }
    }
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            baud: 921_600,
            answer_timeout_ms: 1000,
            sample_timeout_ms: 2000,
            retries: 2,
        }
    }
}

impl Default for ChannelConfig {
    fn default() -> Self {
        Self {
            sample_rate_hz: 1000,
            channels: Vec::new(),
            settle_samples: 50,
            samples_per_cycle: 100,
            stages: 5,
            pilot_cycles: 10,
            target_offset_u_v: 0.3e-6,
            min_cycles: 5,
            max_cycles: 200,
            outlier_threshold: 4.0,
            max_lost_fraction: 0.01,
            allan_pilot_s: 0.0,
        }
    }
}

impl Default for VerificationConfig {
    fn default() -> Self {
        Self {
            zero_limit_v: 20e-6,
            reference_limit_v: 100e-6,
            coverage_k: 2.0,
            cycles: 0,
        }
    }
}

/// A validated configuration, ready to use, plus the TOML text it came from.
#[derive(Debug, Clone)]
pub struct Config {
    /// The parsed settings.
    pub station: StationConfig,
    /// Board selectors, parsed.
    pub boards: Vec<BoardSelector>,
    /// The configuration as stored with every run (normalized TOML with all defaults).
    pub toml: String,
}

impl Config {
    /// Reads and validates a configuration file; errors name the file and the key.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading station configuration {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in station configuration {}", path.display()))
    }

    /// Parses and validates configuration text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let station: StationConfig = toml::from_str(text)?;
        Self::from_station(station)
    }

    /// Validates a configuration built in code.
    pub fn from_station(station: StationConfig) -> anyhow::Result<Self> {
        let r = &station.reference;
        if !(r.value_v.is_finite() && r.value_v > 0.0) {
            bail!(
                "reference.value_v = {} must be a positive voltage",
                r.value_v
            );
        }
        if !(r.u_v.is_finite() && r.u_v >= 0.0) {
            bail!("reference.u_v = {} must be ≥ 0", r.u_v);
        }
        if !(r.gain_tolerance > 0.0 && r.gain_tolerance < 0.5) {
            bail!(
                "reference.gain_tolerance = {} must be in (0, 0.5)",
                r.gain_tolerance
            );
        }
        let c = &station.channels;
        if c.sample_rate_hz == 0 {
            bail!("channels.sample_rate_hz must be > 0");
        }
        if c.samples_per_cycle < 2 {
            bail!(
                "channels.samples_per_cycle = {} must be ≥ 2",
                c.samples_per_cycle
            );
        }
        if c.stages == 0 {
            bail!("channels.stages must be ≥ 1");
        }
        if c.pilot_cycles < 2 {
            bail!("channels.pilot_cycles = {} must be ≥ 2", c.pilot_cycles);
        }
        if c.min_cycles < 2 || c.min_cycles > c.max_cycles {
            bail!(
                "channels.min_cycles = {} and max_cycles = {} must satisfy 2 ≤ min ≤ max",
                c.min_cycles,
                c.max_cycles
            );
        }
        if !(c.target_offset_u_v.is_finite() && c.target_offset_u_v > 0.0) {
            bail!(
                "channels.target_offset_u_v = {} must be a positive voltage",
                c.target_offset_u_v
            );
        }
        if !(c.outlier_threshold.is_finite() && c.outlier_threshold > 0.0) {
            bail!("channels.outlier_threshold must be > 0");
        }
        if !(0.0..1.0).contains(&c.max_lost_fraction) {
            bail!(
                "channels.max_lost_fraction = {} must be in [0, 1)",
                c.max_lost_fraction
            );
        }
        if !(c.allan_pilot_s.is_finite() && c.allan_pilot_s >= 0.0) {
            bail!("channels.allan_pilot_s = {} must be ≥ 0", c.allan_pilot_s);
        }
        if c.allan_pilot_s > 0.0
            && c.allan_pilot_s * f64::from(c.sample_rate_hz) < 8.0 * c.samples_per_cycle as f64
        {
            bail!(
                "channels.allan_pilot_s = {} must cover at least 8 cycles of samples_per_cycle",
                c.allan_pilot_s
            );
        }
        let v = &station.verification;
        if !(v.zero_limit_v > 0.0 && v.reference_limit_v > 0.0 && v.coverage_k >= 1.0) {
            bail!("verification limits must be > 0 and coverage_k ≥ 1");
        }
        station.lease.validate()?;
        station.http.validate()?;
        let n = &station.noise;
        if !(n.duration_s.is_finite() && n.duration_s > 0.0) || n.sample_rate_hz == 0 {
            bail!("noise.duration_s and noise.sample_rate_hz must be > 0");
        }
        let max = strapcal_procedures::allan::OctavePass::MAX_SAMPLES;
        if !(4..=max).contains(&n.samples()) {
            bail!(
                "noise.duration_s × noise.sample_rate_hz = {} samples must be in 4 ..= {max}",
                n.samples()
            );
        }
        if !(n.confidence > 0.0 && n.confidence < 1.0) {
            bail!("noise.confidence = {} must be in (0, 1)", n.confidence);
        }
        station.can.validate()?;
        station.sensors.validate()?;
        station
            .acceptance
            .validate(&station.sensors.rates_deg_s, &station.thermal.setpoints_c)?;
        station.thermal.validate()?;
        let boards = station
            .boards
            .iter()
            .enumerate()
            .map(|(i, s)| BoardSelector::parse(s).with_context(|| format!("boards[{i}] = {s:?}")))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let toml = toml::to_string_pretty(&station).context("serializing the configuration")?;
        Ok(Self {
            station,
            boards,
            toml,
        })
    }

    /// Link timing for board drivers.
    pub fn link_settings(&self) -> LinkSettings {
        let l = &self.station.link;
        LinkSettings {
            answer_timeout: Duration::from_millis(l.answer_timeout_ms),
            sample_timeout: Duration::from_millis(l.sample_timeout_ms),
            retries: l.retries,
        }
    }

    /// CANopen timing for [`strapcal_drivers::can::CanBoard`].
    pub fn can_settings(&self) -> strapcal_drivers::can::CanSettings {
        let c = &self.station.can;
        strapcal_drivers::can::CanSettings {
            sdo_timeout: c.sdo_timeout(),
            sample_timeout: Duration::from_millis(self.station.link.sample_timeout_ms),
            heartbeat_consumer_time: c.heartbeat_timeout(),
            sdo_retries: self.station.link.retries,
        }
    }

    /// Serial line settings.
    pub fn serial_settings(&self) -> SerialSettings {
        SerialSettings {
            baud: self.station.link.baud,
        }
    }

    /// The reference as the procedures see it.
    pub fn reference(&self) -> Reference {
        Reference {
            value_v: self.station.reference.value_v,
            u_v: self.station.reference.u_v,
        }
    }

    /// Cycle planning settings.
    pub fn cycle_plan(&self) -> CyclePlanConfig {
        let c = &self.station.channels;
        CyclePlanConfig {
            target_offset_u_v: c.target_offset_u_v,
            min_cycles: c.min_cycles,
            max_cycles: c.max_cycles,
            stages: c.stages,
        }
    }

    /// The outlier rule.
    pub fn outlier_rule(&self) -> OutlierRule {
        OutlierRule {
            threshold: self.station.channels.outlier_threshold,
        }
    }

    /// Verification limits.
    pub fn verification_limits(&self) -> VerificationLimits {
        let v = &self.station.verification;
        VerificationLimits {
            zero_limit_v: v.zero_limit_v,
            reference_limit_v: v.reference_limit_v,
            coverage_k: v.coverage_k,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self::from_station(StationConfig::default()).expect("the default configuration is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_default() {
        let config = Config::parse("").unwrap();
        assert_eq!(config.station, StationConfig::default());
    }

    #[test]
    fn example_file_parses() {
        let text = include_str!("../examples/station.toml");
        let config = Config::parse(text).unwrap();
        assert_eq!(config.boards.len(), config.station.boards.len());
    }

    #[test]
    fn unknown_key_is_named() {
        let err = Config::parse("[channels]\nstagez = 3\n").unwrap_err();
        assert!(format!("{err:#}").contains("stagez"), "{err:#}");
    }

    #[test]
    fn bad_values_are_named() {
        let err = Config::parse("[channels]\nmin_cycles = 50\nmax_cycles = 10\n").unwrap_err();
        assert!(format!("{err:#}").contains("min_cycles"), "{err:#}");
        let err = Config::parse("[reference]\nvalue_v = -1.0\n").unwrap_err();
        assert!(format!("{err:#}").contains("reference.value_v"), "{err:#}");
        let err = Config::parse("[noise]\nconfidence = 1.5\n").unwrap_err();
        assert!(format!("{err:#}").contains("noise.confidence"), "{err:#}");
        let err = Config::parse("[sensors]\npositions = 7\n").unwrap_err();
        assert!(format!("{err:#}").contains("sensors.positions"), "{err:#}");
        let err = Config::parse("[sensors.limits]\ngyro_bias_deg_h = -1\n").unwrap_err();
        assert!(format!("{err:#}").contains("gyro_bias_deg_h"), "{err:#}");
        let err = Config::parse("boards = [\"usb:/dev/x\"]\n").unwrap_err();
        assert!(format!("{err:#}").contains("boards[0]"), "{err:#}");
    }

    #[test]
    fn rate_steps_are_whole_revolutions_or_refused_naming_the_key() {
        // Issue 10: the dwell of 2 s made 20° at 10 °/s; a rate step is now whole turns.
        let config = Config::parse("").unwrap();
        let s = &config.station.sensors;
        assert_eq!(s.rate_samples(10.0), 36_000, "one turn at 10 °/s, 1 kHz");
        assert_eq!(s.rate_samples(-30.0), 12_000);
        for bad in ["1.5", "0", "-1", "0.25"] {
            let err = Config::parse(&format!("[sensors]\nrate_turns = {bad}\n")).unwrap_err();
            let text = format!("{err:#}");
            assert!(
                text.contains("sensors.rate_turns") && text.contains("whole"),
                "{text}"
            );
        }
        let two = Config::parse("[sensors]\nrate_turns = 2\n").unwrap();
        assert_eq!(two.station.sensors.rate_samples(20.0), 36_000);
        // A rate too slow for 10⁷ samples names the rate and the key.
        let err = Config::parse("[sensors]\nrates_deg_s = [0.01]\n").unwrap_err();
        assert!(
            format!("{err:#}").contains("sensors.rates_deg_s: 0.01"),
            "{err:#}"
        );
        let err = Config::parse("[sensors]\ntable_rate_u_ppm = -3\n").unwrap_err();
        assert!(
            format!("{err:#}").contains("sensors.table_rate_u_ppm"),
            "{err:#}"
        );
    }
}
