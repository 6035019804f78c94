//! The `[acceptance]` section: the product specification a compensated block is accepted
//! against (`--procedure acceptance`, docs/acceptance.md), and where it is tested.

use anyhow::bail;
use serde::{Deserialize, Serialize};

/// The product specification and the test points of the acceptance procedure.
///
/// At each test point the limit on an axis' residual (compensated output − known input) is
/// `bias + scale·|input|`: a bias term and a scale-and-alignment term proportional to the
/// size of the input vector (gravity, or table rate plus Earth rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AcceptanceConfig {
    /// Accelerometer bias limit, mg (1 mg = 9.80665·10⁻³ m/s²).
    pub accel_bias_limit_mg: f64,
    /// Accelerometer scale and alignment limit, ppm of |input|.
    pub accel_scale_limit_ppm: f64,
    /// Gyro bias limit, °/h.
    pub gyro_bias_limit_deg_h: f64,
    /// Gyro scale and alignment limit, ppm of |input|.
    pub gyro_scale_limit_ppm: f64,
    /// Coverage factor of the guard band (ILAC-G8: pass only when value ± k·u is inside).
    pub coverage_k: f64,
    /// Static test positions (1–12): gravity along (1, 2, 2)/3 and its signed permutations,
    /// none of them a face, an edge or a body diagonal the fits or verifications use.
    pub positions: usize,
    /// Heading of the static positions, degrees (the fits use 0).
    pub heading_deg: f64,
    /// Table rates, °/s: each about +X, −X, +Y, … (the fits use `sensors.rates_deg_s`).
    pub rates_deg_s: Vec<f64>,
    /// Chamber temperatures, °C, at which every point is measured again after a soak
    /// (`[thermal]`'s soak criteria); empty: only where the block is. Needs a chamber; none
    /// may be a soak setpoint of the thermal calibration (`thermal.setpoints_c`).
    pub temperatures_c: Vec<f64>,
    /// Run the acceptance right after every `full` or `thermal` run that passed and wrote
    /// its model into the block (a second stored run, procedure `acceptance`).
    pub after_calibration: bool,
}

impl Default for AcceptanceConfig {
    fn default() -> Self {
        Self {
            accel_bias_limit_mg: 0.1,
            accel_scale_limit_ppm: 50.0,
            gyro_bias_limit_deg_h: 1.0,
            gyro_scale_limit_ppm: 50.0,
            coverage_k: 2.0,
            positions: 6,
            heading_deg: 30.0,
            rates_deg_s: vec![15.0, 45.0],
            temperatures_c: Vec::new(),
            after_calibration: false,
        }
    }
}

impl AcceptanceConfig {
    /// Checks the ranges; errors name the key. `fit_rates_deg_s` and `fit_setpoints_c` are
    /// the rates and chamber setpoints the fits use.
    pub fn validate(&self, fit_rates_deg_s: &[f64], fit_setpoints_c: &[f64]) -> anyhow::Result<()> {
        for (key, v) in [
            ("accel_bias_limit_mg", self.accel_bias_limit_mg),
            ("accel_scale_limit_ppm", self.accel_scale_limit_ppm),
            ("gyro_bias_limit_deg_h", self.gyro_bias_limit_deg_h),
            ("gyro_scale_limit_ppm", self.gyro_scale_limit_ppm),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("acceptance.{key} = {v} must be > 0");
            }
        }
        if !(self.coverage_k.is_finite() && self.coverage_k >= 1.0) {
            bail!("acceptance.coverage_k = {} must be ≥ 1", self.coverage_k);
        }
        if !(1..=12).contains(&self.positions) {
            bail!(
                "acceptance.positions = {} must be in 1 ..= 12",
                self.positions
            );
        }
        if !self.heading_deg.is_finite() {
            bail!("acceptance.heading_deg must be finite");
        }
        for r in &self.rates_deg_s {
            if !(r.is_finite() && *r > 0.0 && *r <= 500.0) {
                bail!("acceptance.rates_deg_s: {r} must be in (0, 500] °/s");
            }
            if fit_rates_deg_s.iter().any(|f| (f.abs() - r).abs() < 1e-9) {
                bail!(
                    "acceptance.rates_deg_s: {r} °/s is a rate the gyro fit uses \
                     (sensors.rates_deg_s): acceptance tests at points no fit used"
                );
            }
        }
        for t in &self.temperatures_c {
            if !(t.is_finite() && (-100.0..=200.0).contains(t)) {
                bail!("acceptance.temperatures_c: {t} must be in [-100, 200] °C");
            }
            if fit_setpoints_c.iter().any(|f| (f - t).abs() < 1.0) {
                bail!(
                    "acceptance.temperatures_c: {t} °C is within 1 °C of a setpoint the thermal \
                     fit uses (thermal.setpoints_c): acceptance tests at points no fit used"
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperatures_at_a_fit_setpoint_or_out_of_range_are_refused() {
        let c = AcceptanceConfig {
            temperatures_c: vec![5.0, 40.0],
            ..AcceptanceConfig::default()
        };
        c.validate(&[10.0], &[-10.0, 25.0, 60.0]).unwrap();
        let e = c.validate(&[10.0], &[40.5]).unwrap_err().to_string();
        assert!(
            e.contains("acceptance.temperatures_c: 40") && e.contains("setpoint"),
            "{e}"
        );
        let hot = AcceptanceConfig {
            temperatures_c: vec![f64::NAN],
            ..AcceptanceConfig::default()
        };
        assert!(hot.validate(&[], &[]).is_err());
    }
}
