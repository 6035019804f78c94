//! The ramp's channel correction. A window's sensor steps are converted with the channel
//! set calibrated just before them, at the board temperature of the channel calibration;
//! on a ramp the block is a few degrees further on by the time the sensors are measured, so
//! the channels' offset and gain drift (up to 5 µV/°C and 10 ppm/°C) would enter the sensor
//! estimates — with opposite signs heating and cooling, an apparent hysteresis. The
//! estimates are moved from the channel set they used to the channel model's set at their
//! own temperature (smooth, and far better known than one window's channel calibration,
//! whose own noise stays in the estimates' covariance: a bound). The channel calibration's
//! own effective temperature is not needed: its stages measure zero before full scale, so on
//! a ramp it sits off its readings' mean by a direction-dependent amount, which the channel
//! model's hysteresis term takes (apparent, not the board's).
//!
//! A reading is r = (v − o)/g · c (`sensor_run`'s conversion: c the nominal SI per volt).
//! With (o', g') instead of (o, g): r' = α·r + β, α = g/g', β = (o − o')·c/g'. A sensor model
//! is linear in its rows — f = S·a + b, ω = M·ω_t + b + G·a — so row i of S (M, G) scales by
//! α_i and b_i becomes α_i·b_i + β_i; the covariance is J·Σ·Jᵀ with J = diag(α of each row).

use nalgebra::DMatrix;
use strapcal_procedures::thermal::{Leg, ThermalModel};

use crate::config::Config;
use crate::station::error::RunError;

/// Per sensor axis (accelerometers x, y, z, gyros x, y, z): r' = α·r + β.
#[derive(Debug, Clone, Copy)]
pub(super) struct ChannelShift {
    alpha: [f64; 6],
    beta: [f64; 6],
}

impl ChannelShift {
    /// From the channel set `used` (what the sensor run converted with; in the channel
    /// model's parameter order, offset and gain per channel) to the model's at `to_c`.
    pub(super) fn to_model(
        channels: &ThermalModel,
        config: &Config,
        used: &[f64],
        to_c: f64,
    ) -> Result<Self, RunError> {
        let s = &config.station.sensors;
        // Not clamped to the model's range: a window's segments at a turn run up to a degree
        // beyond the windows' indexes, and the channels drift on there (the polynomial is
        // followed that far, as the window corrections follow the sensor models).
        let to_values = channels
            .values_on(to_c, Leg::Soak)
            .map_err(|e| RunError::procedure("thermal fit")(e))?;
        if used.len() != to_values.len() {
            return Err(RunError::BadData {
                step: "thermal fit".into(),
                message: format!(
                    "a window's channel set has {} values, the channel model {}",
                    used.len(),
                    to_values.len()
                ),
            });
        }
        let find = |name: &str| {
            channels
                .parameters
                .iter()
                .position(|p| p.name == name)
                .ok_or_else(|| RunError::BadData {
                    step: "thermal fit".into(),
                    message: format!("the channel model has no parameter {name}"),
                })
        };
        let mut alpha = [1.0; 6];
        let mut beta = [0.0; 6];
        for (k, name) in s.accel_channels.iter().chain(&s.gyro_channels).enumerate() {
            let (o, g) = (
                find(&format!("{name}.offset_v"))?,
                find(&format!("{name}.gain"))?,
            );
            let c = if k < 3 {
                s.g_unit_mps2 / s.accel_v_per_g
            } else {
                1f64.to_radians() / s.gyro_v_per_deg_s
            };
            alpha[k] = used[g] / to_values[g];
            beta[k] = (used[o] - to_values[o]) * c / to_values[g];
        }
        Ok(Self { alpha, beta })
    }

    /// The shift back: r = (r' − β)/α.
    pub(super) fn inverse(&self) -> Self {
        Self {
            alpha: self.alpha.map(|a| 1.0 / a),
            beta: std::array::from_fn(|i| -self.beta[i] / self.alpha[i]),
        }
    }

    /// Applies the shift to a triad's parameter values (named as `procedures::sensor`:
    /// `S_xy`, `b_x`, `M_zy`, `G_x`, …; the row is the axis after the underscore);
    /// `first_axis` 0 for the accelerometers, 3 for the gyros. Returns each value's factor.
    pub(super) fn apply_values(
        &self,
        names: &[&str],
        values: &mut [f64],
        first_axis: usize,
    ) -> Vec<f64> {
        let row = |name: &str| match name.split('_').nth(1).and_then(|a| a.chars().next()) {
            Some('x') => 0,
            Some('y') => 1,
            _ => 2,
        };
        let mut jacobian = vec![1.0; names.len()];
        for (j, name) in names.iter().enumerate() {
            let i = first_axis + row(name);
            values[j] *= self.alpha[i];
            jacobian[j] = self.alpha[i];
            if name.starts_with("b_") {
                values[j] += self.beta[i];
            }
        }
        jacobian
    }

    /// [`Self::apply_values`] and the covariance J·Σ·Jᵀ.
    pub(super) fn apply(
        &self,
        names: &[&str],
        values: &mut [f64],
        covariance: &mut DMatrix<f64>,
        first_axis: usize,
    ) {
        let jacobian = self.apply_values(names, values, first_axis);
        for r in 0..names.len() {
            for c in 0..names.len() {
                covariance[(r, c)] *= jacobian[r] * jacobian[c];
            }
        }
    }
}
