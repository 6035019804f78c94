//! The `[sensors]` section: the sensor-level procedures (`--procedure accel|gyro|full`):
//! the site, the positions and rates, dwell times, static detection, verification and the
//! datasheet limits of the block model.

use anyhow::bail;
use serde::{Deserialize, Serialize};
use strapcal_procedures::sensor::{
    AccelLimits, AccelModel, GSensitivityModel, GyroLimits, SensorModel, Site,
};

/// Which accelerometer model to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccelModelChoice {
    /// f = S·a + b, 12 parameters.
    Linear,
    /// With pendulosity χ (A⊥ of X = Y, of Y = Z, of Z = X), 15 parameters; needs tilted
    /// positions (`positions = 12`).
    Pendulosity,
}

/// Which g-sensitivity model to fit for the gyros.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GSensitivityChoice {
    /// Full 3×3 G.
    Full,
    /// Diagonal G.
    PerAxis,
}

/// Datasheet limits of the block model (defaults: A-30 accelerometers, DNG-15 gyros).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorLimitsConfig {
    /// Model name, stored with the limits.
    pub model: String,
    /// Accelerometer bias, ± mg.
    pub accel_bias_mg: f64,
    /// Accelerometer scale-factor error, ± ppm.
    pub accel_scale_error_ppm: f64,
    /// Accelerometer misalignment, ± mrad.
    pub accel_misalignment_mrad: f64,
    /// Gyro drift, ± °/h.
    pub gyro_bias_deg_h: f64,
    /// Gyro g-sensitive drift, ± (°/h)/g.
    pub gyro_g_sensitivity_deg_h_per_g: f64,
    /// Gyro scale-factor error, ± %.
    pub gyro_scale_error_percent: f64,
    /// Gyro misalignment, ± mrad.
    pub gyro_misalignment_mrad: f64,
}

impl Default for SensorLimitsConfig {
    fn default() -> Self {
        let m = SensorModel::a30_dng15();
        Self {
            model: m.name,
            accel_bias_mg: m.accel.bias_mg,
            accel_scale_error_ppm: m.accel.scale_error_ppm,
            accel_misalignment_mrad: m.accel.misalignment_mrad,
            gyro_bias_deg_h: m.gyro.bias_deg_per_h,
            gyro_g_sensitivity_deg_h_per_g: m.gyro.g_sensitivity_deg_per_h_per_g,
            gyro_scale_error_percent: m.gyro.scale_error_percent,
            gyro_misalignment_mrad: m.gyro.misalignment_mrad,
        }
    }
}

/// The sensor-level procedures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// Station latitude, degrees north (gravity and the Earth rate).
    pub latitude_deg: f64,
    /// Station height above the ellipsoid, m.
    pub height_m: f64,
    /// Local gravity, m/s², if measured (e.g. by a gravimeter); absent = WGS-84 normal
    /// gravity at `latitude_deg`, `height_m`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_mps2: Option<f64>,
    /// Accelerometer channels, block axes X, Y, Z, by board channel name.
    pub accel_channels: [String; 3],
    /// Gyro channels, block axes X, Y, Z, by board channel name.
    pub gyro_channels: [String; 3],
    /// Nominal accelerometer output scale, V per g (A-30: 10 V / 30 g).
    pub accel_v_per_g: f64,
    /// The g the accelerometer scale is quoted in, m/s² (the method notes' 9.81).
    pub g_unit_mps2: f64,
    /// Nominal gyro output scale, V per °/s.
    pub gyro_v_per_deg_s: f64,
    /// Sample rate, Hz.
    pub sample_rate_hz: u32,
    /// Samples discarded after every move or rate change.
    pub settle_samples: usize,
    /// Recording time per static position, s (a rate step records `rate_turns` whole
    /// revolutions instead).
    pub dwell_s: f64,
    /// Whole table revolutions recorded per rate step: an integer ≥ 1. The horizontal Earth
    /// rate turns in the block frame and averages out only over whole revolutions.
    pub rate_turns: f64,
    /// Standard uncertainty of the table's rate, ppm of the rate, from its calibration
    /// certificate (0: the commanded rate is exact, as on the simulated table). It enters
    /// each rate segment's uncertainty along the table axis and the whole-revolution term.
    pub table_rate_u_ppm: f64,
    /// Length of an Allan pilot at the first position before the steps, s (0 = off). When
    /// on, every segment mean's uncertainty is at least the fitted Allan model's deviation
    /// at the dwell and at the run's span (`procedures::sensor::segments::allan_floor`), so
    /// drift and bias instability are not averaged away as if they were white.
    pub allan_pilot_s: f64,
    /// Static positions of the fit: 6 (faces), 12 (edges) or 24 (faces × 4 headings).
    pub positions: usize,
    /// Tilted positions (gravity along a body diagonal) re-measured to verify, 0 … 8.
    pub verify_positions: usize,
    /// Table rates of the gyro fit, °/s; each about every axis in both senses.
    pub rates_deg_s: Vec<f64>,
    /// Table rates re-measured to verify, °/s; each about every axis in both senses.
    pub verify_rates_deg_s: Vec<f64>,
    /// Record the steps forward and then again backward (A B … B A): a drift linear in time
    /// then sits at the run's midpoint for every position and rate alike, so it cancels in
    /// every estimate instead of aliasing into scale factors and misalignments. The ramp
    /// method of procedure `thermal` sets it; it doubles the run.
    pub palindrome: bool,
    /// How often a step found moving is repeated before the run fails.
    pub max_repeats: usize,
    /// False-alarm probability of the motion test per axis and step.
    pub motion_significance: f64,
    /// Largest angle between the measured and expected gravity direction, degrees.
    pub max_tilt_deg: f64,
    /// Accelerometer model.
    pub accel_model: AccelModelChoice,
    /// Gyro g-sensitivity model.
    pub g_sensitivity: GSensitivityChoice,
    /// Verification: largest accelerometer residual accepted, ± mg.
    pub verify_accel_limit_mg: f64,
    /// Verification: largest gyro residual accepted, ± °/h.
    pub verify_gyro_limit_deg_h: f64,
    /// Datasheet limits.
    pub limits: SensorLimitsConfig,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        let site = Site::default();
        Self {
            latitude_deg: site.latitude_deg,
            height_m: site.height_m,
            gravity_mps2: None,
            accel_channels: ["ax".into(), "ay".into(), "az".into()],
            gyro_channels: ["gx".into(), "gy".into(), "gz".into()],
            accel_v_per_g: 10.0 / 30.0,
            g_unit_mps2: 9.81,
            gyro_v_per_deg_s: 10.0 / 60.0,
            sample_rate_hz: 1000,
            settle_samples: 50,
            dwell_s: 2.0,
            rate_turns: 1.0,
            table_rate_u_ppm: 0.0,
            allan_pilot_s: 0.0,
            positions: 6,
            verify_positions: 4,
            rates_deg_s: vec![10.0, 30.0],
            verify_rates_deg_s: vec![20.0],
            palindrome: false,
            max_repeats: 2,
            motion_significance: 1e-6,
            max_tilt_deg: 10.0,
            accel_model: AccelModelChoice::Linear,
            g_sensitivity: GSensitivityChoice::Full,
            verify_accel_limit_mg: 0.05,
            verify_gyro_limit_deg_h: 0.2,
            limits: SensorLimitsConfig::default(),
        }
    }
}

impl SensorsConfig {
    /// The site as the fits see it.
    pub fn site(&self) -> Site {
        Site {
            latitude_deg: self.latitude_deg,
            height_m: self.height_m,
        }
    }

    /// Local gravity: the configured value or WGS-84 normal gravity at the site, m/s².
    pub fn gravity(&self) -> f64 {
        self.gravity_mps2.unwrap_or_else(|| {
            self.site()
                .gravity_m_per_s2()
                .unwrap_or(strapcal_procedures::sensor::STANDARD_GRAVITY_M_PER_S2)
        })
    }

    /// Samples recorded per step.
    pub fn dwell_samples(&self) -> usize {
        (self.dwell_s * f64::from(self.sample_rate_hz)).round() as usize
    }

    /// Samples recorded per rate step at `rate_deg_s`: `rate_turns` whole revolutions,
    /// rounded to the nearest sample.
    pub fn rate_samples(&self, rate_deg_s: f64) -> usize {
        (self.rate_turns * 360.0 / rate_deg_s.abs() * f64::from(self.sample_rate_hz)).round()
            as usize
    }

    /// The accelerometer model.
    pub fn accel_model(&self) -> AccelModel {
        match self.accel_model {
            AccelModelChoice::Linear => AccelModel::Linear,
            AccelModelChoice::Pendulosity => AccelModel::PENDULOSITY_CYCLIC,
        }
    }

    /// The g-sensitivity model.
    pub fn g_sensitivity_model(&self) -> GSensitivityModel {
        match self.g_sensitivity {
            GSensitivityChoice::Full => GSensitivityModel::Full,
            GSensitivityChoice::PerAxis => GSensitivityModel::PerAxis,
        }
    }

    /// The datasheet limits.
    pub fn sensor_model(&self, coverage_k: f64) -> SensorModel {
        let l = &self.limits;
        SensorModel {
            name: l.model.clone(),
            accel: AccelLimits {
                bias_mg: l.accel_bias_mg,
                scale_error_ppm: l.accel_scale_error_ppm,
                misalignment_mrad: l.accel_misalignment_mrad,
                pendulosity_ug_per_g2: None,
            },
            gyro: GyroLimits {
                bias_deg_per_h: l.gyro_bias_deg_h,
                g_sensitivity_deg_per_h_per_g: l.gyro_g_sensitivity_deg_h_per_g,
                scale_error_percent: l.gyro_scale_error_percent,
                misalignment_mrad: l.gyro_misalignment_mrad,
            },
            coverage_k,
        }
    }

    /// Checks every value; errors name the key.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !(self.latitude_deg.is_finite() && self.latitude_deg.abs() <= 90.0) {
            bail!(
                "sensors.latitude_deg = {} must be in [−90, 90]",
                self.latitude_deg
            );
        }
        if !(self.height_m.is_finite() && self.height_m.abs() < 20_000.0) {
            bail!("sensors.height_m = {} must be within ±20 km", self.height_m);
        }
        if let Some(g) = self.gravity_mps2
            && !(9.7..=9.9).contains(&g)
        {
            bail!("sensors.gravity_mps2 = {g} must be in [9.7, 9.9] m/s²");
        }
        for (key, v) in [
            ("accel_v_per_g", self.accel_v_per_g),
            ("g_unit_mps2", self.g_unit_mps2),
            ("gyro_v_per_deg_s", self.gyro_v_per_deg_s),
            ("dwell_s", self.dwell_s),
            ("motion_significance", self.motion_significance),
            ("max_tilt_deg", self.max_tilt_deg),
            ("verify_accel_limit_mg", self.verify_accel_limit_mg),
            ("verify_gyro_limit_deg_h", self.verify_gyro_limit_deg_h),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("sensors.{key} = {v} must be > 0");
            }
        }
        if !(self.allan_pilot_s.is_finite() && self.allan_pilot_s >= 0.0) {
            bail!("sensors.allan_pilot_s = {} must be ≥ 0", self.allan_pilot_s);
        }
        if self.allan_pilot_s > 0.0 && self.allan_pilot_s * f64::from(self.sample_rate_hz) < 1000.0
        {
            bail!(
                "sensors.allan_pilot_s = {} must cover at least 1000 samples",
                self.allan_pilot_s
            );
        }
        if self.motion_significance >= 0.5 {
            bail!("sensors.motion_significance must be < 0.5");
        }
        if self.sample_rate_hz == 0 {
            bail!("sensors.sample_rate_hz must be > 0");
        }
        if !(10..=10_000_000).contains(&self.dwell_samples()) {
            bail!(
                "sensors.dwell_s × sample_rate_hz = {} samples must be in 10 ..= 10⁷",
                self.dwell_samples()
            );
        }
        if ![6, 12, 24].contains(&self.positions) {
            bail!("sensors.positions = {} must be 6, 12 or 24", self.positions);
        }
        if self.verify_positions > 8 {
            bail!(
                "sensors.verify_positions = {} must be ≤ 8",
                self.verify_positions
            );
        }
        if self.accel_model == AccelModelChoice::Pendulosity && self.positions != 12 {
            bail!("sensors.accel_model = \"pendulosity\" needs positions = 12 (tilted positions)");
        }
        for (key, rates) in [
            ("rates_deg_s", &self.rates_deg_s),
            ("verify_rates_deg_s", &self.verify_rates_deg_s),
        ] {
            if let Some(r) = rates.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
                bail!("sensors.{key}: {r} must be > 0 (both senses are run)");
            }
        }
        if self.rates_deg_s.is_empty() {
            bail!("sensors.rates_deg_s must name at least one rate");
        }
        if !(self.rate_turns.is_finite()
            && self.rate_turns >= 1.0
            && self.rate_turns <= 1000.0
            && self.rate_turns.fract() == 0.0)
        {
            bail!(
                "sensors.rate_turns = {}: a rate step records whole table revolutions (the \
                 horizontal Earth rate averages out only over whole turns), so it must be a \
                 whole number in 1 ..= 1000",
                self.rate_turns
            );
        }
        if !(self.table_rate_u_ppm.is_finite() && (0.0..=1e4).contains(&self.table_rate_u_ppm)) {
            bail!(
                "sensors.table_rate_u_ppm = {} must be in 0 ..= 10 000",
                self.table_rate_u_ppm
            );
        }
        for (key, rates) in [
            ("rates_deg_s", &self.rates_deg_s),
            ("verify_rates_deg_s", &self.verify_rates_deg_s),
        ] {
            for &r in rates.iter() {
                let n = self.rate_samples(r);
                if !(10..=10_000_000).contains(&n) {
                    bail!(
                        "sensors.{key}: {r} °/s needs {n} samples for {} revolution(s) \
                         (sensors.rate_turns) at {} Hz; a rate step must be 10 ..= 10⁷ samples",
                        self.rate_turns,
                        self.sample_rate_hz
                    );
                }
            }
        }
        let l = &self.limits;
        for (key, v) in [
            ("accel_bias_mg", l.accel_bias_mg),
            ("accel_scale_error_ppm", l.accel_scale_error_ppm),
            ("accel_misalignment_mrad", l.accel_misalignment_mrad),
            ("gyro_bias_deg_h", l.gyro_bias_deg_h),
            (
                "gyro_g_sensitivity_deg_h_per_g",
                l.gyro_g_sensitivity_deg_h_per_g,
            ),
            ("gyro_scale_error_percent", l.gyro_scale_error_percent),
            ("gyro_misalignment_mrad", l.gyro_misalignment_mrad),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("sensors.limits.{key} = {v} must be > 0");
            }
        }
        let mut names: Vec<&String> = self
            .accel_channels
            .iter()
            .chain(&self.gyro_channels)
            .collect();
        names.sort();
        names.dedup();
        if names.len() != 6 {
            bail!("sensors.accel_channels and gyro_channels must name six different channels");
        }
        Ok(())
    }
}
