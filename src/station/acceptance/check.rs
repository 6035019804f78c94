//! The model in the block against the device's stored sets, and the stored covariances the
//! residuals' uncertainties come from.

use nalgebra::{DMatrix, DVector, Vector3};
use strapcal_drivers::SerialNumber;
use strapcal_drivers::nvm::BlockModel;
use strapcal_procedures::sensor::channel_errors::{
    ChannelUncertainty, accel_channel_share, gyro_channel_share,
};

use super::prediction_u;
use crate::config::Config;
use crate::model_image::{Builder, software_version};
use crate::station::error::RunError;
use crate::storage::Store;

/// Why the block's model is not the device's current one (empty: it is): a stale set, or
/// contents that differ from the sets the metadata names (corrupted).
pub(super) async fn model_against_store(
    in_block: &BlockModel,
    store: &Store,
    config: &Config,
    serial: &SerialNumber,
) -> anyhow::Result<Vec<String>> {
    let Some(sources) = store.model_sources(serial).await? else {
        return Ok(vec![format!(
            "{serial} has no stored set: the block's model matches nothing this station stored"
        )]);
    };
    let builder = Builder {
        config,
        software_version: software_version(),
    };
    let expected = match builder.build(&sources) {
        Ok(m) => m,
        Err(e) => return Ok(vec![format!("the stored sets make no model: {e}")]),
    };
    let mut reasons = Vec::new();
    for want in &expected.metadata.sets {
        match in_block.metadata.set(want.kind) {
            Some(have) if have.set_id == want.set_id && have.sha256 == want.sha256 => {}
            Some(have) => reasons.push(format!(
                "stale model: the block's {} set is set {} (run {}), the current one is set {} \
                 (run {})",
                want.kind.name(),
                have.set_id,
                have.run_id,
                want.set_id,
                want.run_id
            )),
            None => reasons.push(format!(
                "stale model: the block's model has no {} set, the current one is set {} (run {})",
                want.kind.name(),
                want.set_id,
                want.run_id
            )),
        }
    }
    for have in &in_block.metadata.sets {
        if expected.metadata.set(have.kind).is_none() {
            reasons.push(format!(
                "the block's model names {} set {} (run {}), which is not a current set",
                have.kind.name(),
                have.set_id,
                have.run_id
            ));
        }
    }
    if reasons.is_empty() {
        let sections = [
            ("channels", in_block.channels == expected.channels),
            ("axes", in_block.axes == expected.axes),
            (
                "accelerometers",
                in_block.accelerometers == expected.accelerometers,
            ),
            ("gyros", in_block.gyros == expected.gyros),
            ("thermal", in_block.thermal == expected.thermal),
            (
                "temperature sensors",
                in_block.temperature_sensors == expected.temperature_sensors,
            ),
        ];
        for (name, same) in sections {
            if !same {
                reasons.push(format!(
                    "corrupted model: the block's {name} section differs from the stored sets \
                     its metadata names"
                ));
            }
        }
    }
    Ok(reasons)
}

/// The current sets' covariances, for the model's share of a residual's uncertainty.
#[derive(Debug, Default)]
pub(super) struct StoredCovariances {
    accel: Option<Vec<Vec<f64>>>,
    gyro: Option<Vec<Vec<f64>>>,
    /// The thermal model's share, when the device has a thermal set.
    thermal: Option<super::thermal_u::ThermalShare>,
}

/// The current sets' covariances of `serial`, without the channel calibration's share: a
/// compensated output through the channel set the sensors were fitted against does not carry
/// it (`procedures::sensor::channel_errors::accel_channel_share`).
pub(super) async fn sets(
    store: &Store,
    serial: &SerialNumber,
    config: &Config,
) -> Result<StoredCovariances, RunError> {
    let bad = |message: String| RunError::BadData {
        step: "model".into(),
        message,
    };
    let Some(view) = store
        .current_coefficients(serial)
        .await
        .map_err(|e| bad(e.to_string()))?
    else {
        return Ok(StoredCovariances::default());
    };
    let s = &config.station.sensors;
    let r = &config.station.reference;
    let triad = |names: &[String; 3], reading_per_v: f64| {
        let mut u_offset_v = [0.0; 3];
        let mut gain = [1.0; 3];
        let mut u_gain = [0.0; 3];
        for (k, name) in names.iter().enumerate() {
            let c = view.channels.iter().find(|c| &c.name == name)?;
            u_offset_v[k] = c.offset_u_v;
            gain[k] = c.gain;
            u_gain[k] = c.gain_u;
        }
        Some(ChannelUncertainty::from_channels(
            u_offset_v,
            gain,
            u_gain,
            [reading_per_v; 3],
            r.u_v / r.value_v,
        ))
    };
    let without = |cov: &[Vec<f64>], share: Option<DMatrix<f64>>| -> Vec<Vec<f64>> {
        let n = cov.len();
        (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        let sub = share
                            .as_ref()
                            .filter(|m| m.nrows() == n)
                            .map_or(0.0, |m| m[(i, j)]);
                        cov[i][j] - sub
                    })
                    .collect()
            })
            .collect()
    };
    let values =
        |p: &[crate::storage::ParameterView]| p.iter().map(|p| p.value).collect::<Vec<_>>();
    let accel = view.accelerometer.as_ref().map(|a| {
        let share = triad(&s.accel_channels, s.g_unit_mps2 / s.accel_v_per_g)
            .map(|c| accel_channel_share(&values(&a.estimate.parameters), &c));
        without(&a.estimate.covariance, share)
    });
    let gyro = view.gyro.as_ref().map(|g| {
        let share = triad(&s.gyro_channels, 1f64.to_radians() / s.gyro_v_per_deg_s)
            .map(|c| gyro_channel_share(&values(&g.estimate.parameters), &c));
        without(&g.estimate.covariance, share)
    });
    let thermal = view.thermal.as_ref().map(|t| {
        super::thermal_u::ThermalShare::new(
            &t.set,
            s.accel_channels.clone(),
            s.gyro_channels.clone(),
            s.g_unit_mps2 / s.accel_v_per_g,
            1f64.to_radians() / s.gyro_v_per_deg_s,
        )
    });
    Ok(StoredCovariances {
        accel,
        gyro,
        thermal,
    })
}

/// `c` with the rows and columns `replaced` zeroed (parameters the block's thermal model
/// replaces: their reference covariance no longer applies).
fn without_rows(c: &[Vec<f64>], replaced: &[usize]) -> Vec<Vec<f64>> {
    c.iter()
        .enumerate()
        .map(|(i, row)| {
            row.iter()
                .enumerate()
                .map(|(j, &x)| {
                    if replaced.contains(&i) || replaced.contains(&j) {
                        0.0
                    } else {
                        x
                    }
                })
                .collect()
        })
        .collect()
}

impl StoredCovariances {
    /// u of the accelerometer model's prediction at true specific force `a` (parameters
    /// S row-major, b, then χ with the cyclic ⊥ axes), the block's sensors at `t_c`
    /// (accelerometers', gyros', °C; NaN: not known, the thermal share is left out).
    pub(super) fn accel_u(&self, a: &Vector3<f64>, t_c: [f64; 2]) -> Vector3<f64> {
        let Some(c) = &self.accel else {
            return Vector3::zeros();
        };
        let perp = [1, 2, 0];
        let thermal = self.thermal.as_ref().filter(|_| t_c[0].is_finite());
        let c = match thermal {
            Some(t) => without_rows(c, &t.replaced_accel()),
            None => c.clone(),
        };
        let reference = prediction_u(&c, |i, j: &mut DVector<f64>| {
            for k in 0..3 {
                j[3 * i + k] = a[k];
            }
            j[9 + i] = 1.0;
            if j.len() >= 15 {
                j[12 + i] = a[i] * a[perp[i]];
            }
        });
        match thermal {
            Some(t) => reference.zip_map(&t.accel_u(a, t_c[0]), |r, t| r.hypot(t)),
            None => reference,
        }
    }

    /// u of the gyro model's prediction at true rate `w` and specific force `a` (M, b, then
    /// G per axis (15 parameters) or full (21)), the block's sensors at `t_c` as for
    /// [`Self::accel_u`].
    pub(super) fn gyro_u(&self, w: &Vector3<f64>, a: &Vector3<f64>, t_c: [f64; 2]) -> Vector3<f64> {
        let Some(c) = &self.gyro else {
            return Vector3::zeros();
        };
        let thermal = self
            .thermal
            .as_ref()
            .filter(|_| t_c[0].is_finite() && t_c[1].is_finite());
        let c = match thermal {
            Some(t) => without_rows(c, &t.replaced_gyro(c.len())),
            None => c.clone(),
        };
        let reference = prediction_u(&c, |i, j: &mut DVector<f64>| {
            for k in 0..3 {
                j[3 * i + k] = w[k];
            }
            j[9 + i] = 1.0;
            if j.len() >= 21 {
                for k in 0..3 {
                    j[12 + 3 * i + k] = a[k];
                }
            } else if j.len() >= 15 {
                j[12 + i] = a[i];
            }
        });
        match thermal {
            Some(t) => reference.zip_map(&t.gyro_u(w, a, t_c[1], t_c[0]), |r, t| r.hypot(t)),
            None => reference,
        }
    }
}
