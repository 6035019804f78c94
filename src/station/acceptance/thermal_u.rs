//! The thermal model's share of an acceptance residual's uncertainty.
//!
//! A block with a thermal model replaces the parameters its groups model with p(T) at its own
//! temperature (`docs/nvm.md` §5 step 3). A compensated output then errs, to first order, by
//! J·δp(T): for accelerometer axis i, ∂/∂S_ij = a_j, ∂/∂b_i = 1; for gyro axis i,
//! ∂/∂M_ij = ω_j, ∂/∂b_i = 1, ∂/∂G_ij = a_j; through the channel group, ∂/∂offset = the
//! axis' reading per volt and ∂/∂gain = the reading (≈ the true input). u² = J·C(T)·Jᵀ with
//! C(T) the stored model's covariance at T (`ThermalModel::evaluate`), per group (the groups'
//! cross-covariances are not stored and taken as 0). The reference sets' covariance of a
//! replaced parameter no longer applies ([`Self::replaced_accel`], [`Self::replaced_gyro`]).

use nalgebra::Vector3;
use strapcal_procedures::thermal::ThermalModel;

use crate::storage::ThermalSetView;

const AXES: [&str; 3] = ["x", "y", "z"];

/// The stored thermal groups, and the axis channels they name.
#[derive(Debug, Clone)]
pub(super) struct ThermalShare {
    accel: ThermalModel,
    gyro: ThermalModel,
    channels: ThermalModel,
    accel_channels: [String; 3],
    gyro_channels: [String; 3],
    accel_reading_per_v: f64,
    gyro_reading_per_v: f64,
}

impl ThermalShare {
    /// From the device's current thermal set and the `[sensors]` channel names and scales
    /// (reading per volt: m/s² per V and rad/s per V).
    pub(super) fn new(
        set: &ThermalSetView,
        accel_channels: [String; 3],
        gyro_channels: [String; 3],
        accel_reading_per_v: f64,
        gyro_reading_per_v: f64,
    ) -> Self {
        Self {
            accel: set.accelerometer.model.clone(),
            gyro: set.gyro.model.clone(),
            channels: set.channels.model.clone(),
            accel_channels,
            gyro_channels,
            accel_reading_per_v,
            gyro_reading_per_v,
        }
    }

    /// Indices of the accelerometer set's parameters (S row-major, b, χ) the block replaces.
    pub(super) fn replaced_accel(&self) -> Vec<usize> {
        let mut out = Vec::new();
        for p in &self.accel.parameters {
            for (i, ai) in AXES.iter().enumerate() {
                if p.name == format!("b_{ai}") {
                    out.push(9 + i);
                }
                for (j, aj) in AXES.iter().enumerate() {
                    if p.name == format!("S_{ai}{aj}") {
                        out.push(3 * i + j);
                    }
                }
            }
        }
        out
    }

    /// Indices of the gyro set's parameters (M, b, then G per axis or full, `parameters`
    /// long in all) the block replaces.
    pub(super) fn replaced_gyro(&self, parameters: usize) -> Vec<usize> {
        let mut out = Vec::new();
        for p in &self.gyro.parameters {
            for (i, ai) in AXES.iter().enumerate() {
                if p.name == format!("b_{ai}") {
                    out.push(9 + i);
                }
                for (j, aj) in AXES.iter().enumerate() {
                    if p.name == format!("M_{ai}{aj}") {
                        out.push(3 * i + j);
                    }
                    if p.name == format!("G_{ai}{aj}") {
                        match parameters {
                            21.. => out.push(12 + 3 * i + j),
                            15.. if i == j => out.push(12 + i),
                            _ => {}
                        }
                    }
                }
            }
        }
        out
    }

    /// u per axis of the compensated specific force at true `a` with the accelerometers'
    /// sensor at `t_c` (°C).
    pub(super) fn accel_u(&self, a: &Vector3<f64>, t_c: f64) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let group = share(&self.accel, t_c, |name| {
                (0..3)
                    .find(|&j| name == format!("S_{}{}", AXES[i], AXES[j]))
                    .map(|j| a[j])
                    .or((name == format!("b_{}", AXES[i])).then_some(1.0))
            });
            let channel = &self.accel_channels[i];
            let channels = share(&self.channels, t_c, |name| {
                channel_row(name, channel, self.accel_reading_per_v, a[i])
            });
            (group + channels).sqrt()
        })
    }

    /// u per axis of the compensated rate at true `w` and `a`, the gyros' sensor at
    /// `t_gyro_c` and the accelerometers' (which indexes the channel group) at `t_accel_c`.
    pub(super) fn gyro_u(
        &self,
        w: &Vector3<f64>,
        a: &Vector3<f64>,
        t_gyro_c: f64,
        t_accel_c: f64,
    ) -> Vector3<f64> {
        Vector3::from_fn(|i, _| {
            let group = share(&self.gyro, t_gyro_c, |name| {
                (0..3)
                    .find_map(|j| {
                        if name == format!("M_{}{}", AXES[i], AXES[j]) {
                            Some(w[j])
                        } else if name == format!("G_{}{}", AXES[i], AXES[j]) {
                            Some(a[j])
                        } else {
                            None
                        }
                    })
                    .or((name == format!("b_{}", AXES[i])).then_some(1.0))
            });
            let channel = &self.gyro_channels[i];
            let channels = share(&self.channels, t_accel_c, |name| {
                channel_row(name, channel, self.gyro_reading_per_v, w[i])
            });
            (group + channels).sqrt()
        })
    }
}

/// ∂output/∂parameter of an axis read through `channel`: the reading per volt for its
/// offset, the reading for its gain.
fn channel_row(name: &str, channel: &str, reading_per_v: f64, reading: f64) -> Option<f64> {
    let (of, what) = name.rsplit_once('.')?;
    match (of == channel, what) {
        (true, "offset_v") => Some(reading_per_v),
        (true, "gain") => Some(reading),
        _ => None,
    }
}

/// J·C(T)·Jᵀ of `model` at `t_c` (clamped into its usable range, as the block clamps) for
/// the row `j(name)`; 0 when `t_c` is unknown or the model cannot be evaluated.
fn share(model: &ThermalModel, t_c: f64, j: impl Fn(&str) -> Option<f64>) -> f64 {
    if !t_c.is_finite() {
        return 0.0;
    }
    let [lo, hi] = model.usable_range_c();
    let Ok(at) = model.evaluate(t_c.clamp(lo, hi)) else {
        return 0.0;
    };
    let row: Vec<f64> = model
        .parameters
        .iter()
        .map(|p| j(&p.name).unwrap_or(0.0))
        .collect();
    let mut sum = 0.0;
    for (r, ci) in row.iter().zip(&at.covariance) {
        for (s, cij) in row.iter().zip(ci) {
            sum += r * cij * s;
        }
    }
    sum.max(0.0)
}
