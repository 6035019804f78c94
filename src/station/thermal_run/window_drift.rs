//! The ramp windows' sensor estimates corrected for the parameters' change through each
//! window (`procedures::thermal::window`, W1), iterated with the thermal fit.
//!
//! A window's palindrome cancels a change linear in time, not the curvature of p(T) over
//! the window's span. So on a ramp: fit the model to the windows' estimates, compute each
//! window's bias δ_w from the model at every segment's own temperature (the segment's mean
//! reading of the accelerometers' or the gyros' sensor, calibrated), subtract it from the
//! window's estimate, fit again, until no correction moves by more than
//! [`CONVERGED_FRACTION_OF_U`] of its point's u (at most [`MAX_PASSES`] passes). Held-out
//! windows are corrected with the model of the fitted ones, like any window. The
//! corrections are stored with the group ([`ThermalGroupView::window_corrections`]), so the
//! window's own estimate is the stored point plus its correction. The corrections are made
//! from the model they feed: [`Windows::propagate`] puts that into the model's covariance
//! and the held-out residuals (`procedures::thermal::corrected`, T4–T5).

use nalgebra::DMatrix;
use strapcal_procedures::sensor::{AccelFitConfig, GyroFitConfig, NoiseSource};
use strapcal_procedures::thermal::{
    Leg, ProbeModel, ThermalModel, accel_window_bias, gyro_window_bias, verify_held_out_corrected,
    with_correction_jacobians,
};

use super::channel_shift::ChannelShift;
use super::model::procedure;
use super::setpoint::SetpointResult;
use crate::config::Config;
use crate::station::error::RunError;
use crate::storage::{SetpointView, ThermalGroupView};

/// Passes of correction and refit at most.
pub const MAX_PASSES: usize = 40;
/// The iteration stops when no correction moved by more than this fraction of its point's
/// standard uncertainty.
pub const CONVERGED_FRACTION_OF_U: f64 = 0.01;

/// Which triad a correction is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Triad {
    /// The accelerometers, indexed by the first temperature sensor.
    Accelerometers,
    /// The gyros, indexed by the second.
    Gyros,
}

impl Triad {
    fn sensor(self) -> usize {
        match self {
            Triad::Accelerometers => 0,
            Triad::Gyros => 1,
        }
    }
}

/// The ramp's windows as (W1) needs them.
pub struct Windows<'a> {
    results: &'a [SetpointResult],
    setpoints: &'a [SetpointView],
    /// Per window and segment: the accelerometers' (the core's: the board's too) and the
    /// gyros' calibrated temperature, °C.
    temperatures_c: Vec<Vec<[f64; 2]>>,
    /// The channel model and, per window, the channel set its sensor run converted with.
    channels: &'a ThermalModel,
    used_channels: Vec<&'a [f64]>,
    /// The sign of the block's rate as the ramp began (+1 heating, −1 cooling, 0 unknown).
    start_direction: f64,
    config: &'a Config,
}

impl<'a> Windows<'a> {
    /// The windows of `results` (indexed as `setpoints`), their segments' temperatures from
    /// the sensors' calibrations `probes`, the channel `group` (its points are the
    /// windows' channel sets) and the block's rate as the ramp began (its start soak's last
    /// reading, °C/min: which side of its play the block was on). Errors: a segment
    /// without temperature readings.
    pub fn new(
        results: &'a [SetpointResult],
        setpoints: &'a [SetpointView],
        probes: &[ProbeModel],
        channels: &'a ThermalGroupView,
        start_rate_c_per_min: f64,
        config: &'a Config,
    ) -> Result<Self, RunError> {
        let temperatures_c = results
            .iter()
            .enumerate()
            .map(|(w, r)| {
                r.segments
                    .iter()
                    .map(|(mean, volts)| {
                        let v = volts.ok_or_else(|| RunError::BadData {
                            step: super::model::STEP.into(),
                            message: format!(
                                "window {} (at {:.1} °C): segment {} has no temperature \
                                 readings, which a ramp window needs",
                                w + 1,
                                r.setpoint_c,
                                mean.spec.id
                            ),
                        })?;
                        let c = |k: usize| {
                            probes[k]
                                .to_celsius(v[k], 0.0)
                                .map(|(c, _)| c)
                                .map_err(procedure)
                        };
                        Ok([c(0)?, c(1)?])
                    })
                    .collect()
            })
            .collect::<Result<_, RunError>>()?;
        Ok(Self {
            results,
            setpoints,
            temperatures_c,
            channels: &channels.model,
            used_channels: channels.points.iter().map(|p| &p.values[..]).collect(),
            start_direction: if start_rate_c_per_min.is_finite() {
                start_rate_c_per_min.signum()
            } else {
                0.0
            },
            config,
        })
    }

    /// (W1) of every window for `triad` with `model`: what to subtract from each window's
    /// estimate, once moved to the channel model's set at its index (in the model's
    /// parameter order, which is the estimate's).
    ///
    /// The window's readings were converted with the channel set calibrated before its
    /// sensor run, while the board's channels drift on with the core's temperature: so the
    /// readings the model predicts at a segment are its parameters at the segment's
    /// temperature moved from the channel model's set at the segment's core temperature to
    /// the used set ([`ChannelShift`] inverted), and the fitted result is moved to the
    /// model's set at the window's index, as the window's own estimate is.
    pub fn corrections(
        &self,
        model: &ThermalModel,
        triad: Triad,
    ) -> Result<Vec<Vec<f64>>, RunError> {
        let s = &self.config.station.sensors;
        let k = triad.sensor();
        let first_axis = 3 * k;
        let sensor_error = |e| RunError::Sensor {
            step: format!("{}: ramp window correction", super::model::STEP),
            source: e,
        };
        let h_c = play_half_width_c(model);
        let dead_band_c = self.dead_bands(k, h_c);
        let mut out = Vec::with_capacity(self.results.len());
        for (w, r) in self.results.iter().enumerate() {
            let view = &self.setpoints[w];
            let used = self.used_channels[w];
            let estimate = match triad {
                Triad::Accelerometers => &r.accel.parameters,
                Triad::Gyros => &r.gyro.parameters,
            };
            let names: Vec<&str> = estimate.iter().map(|p| p.name.as_str()).collect();
            let to_model =
                ChannelShift::to_model(self.channels, self.config, used, view.sensor_c[0])?;
            // p(T_w) in the used set.
            let p_w = model
                .values_on(view.sensor_c[k], r.leg)
                .map_err(procedure)?;
            let mut centre = p_w.clone();
            to_model
                .inverse()
                .apply_values(&names, &mut centre, first_axis);
            let params_at = self.temperatures_c[w]
                .iter()
                .zip(&dead_band_c[w])
                .map(|(t, off)| {
                    let mut p = model.values_on(t[k], r.leg).map_err(procedure)?;
                    if *off != 0.0 {
                        // The play's lag behind its steady offset: the mid curve's change.
                        let steady = t[k] - 2.0 * r.leg.sign() * h_c;
                        let (a, b) = (
                            model
                                .values_on(steady + off, Leg::Soak)
                                .map_err(procedure)?,
                            model.values_on(steady, Leg::Soak).map_err(procedure)?,
                        );
                        p.iter_mut()
                            .zip(a.iter().zip(&b))
                            .for_each(|(v, (a, b))| *v += a - b);
                    }
                    ChannelShift::to_model(self.channels, self.config, used, t[0])?
                        .inverse()
                        .apply_values(&names, &mut p, first_axis);
                    Ok(p)
                })
                .collect::<Result<Vec<_>, RunError>>()?;
            let means: Vec<_> = r.segments.iter().map(|(m, _)| *m).collect();
            let bias_used = match triad {
                Triad::Accelerometers => {
                    let cfg = AccelFitConfig {
                        gravity_m_per_s2: s.gravity(),
                        model: s.accel_model(),
                        noise: NoiseSource::Given,
                    };
                    accel_window_bias(&r.accel, &means, &params_at, &centre, &cfg)
                }
                Triad::Gyros => {
                    let cfg = GyroFitConfig {
                        site: s.site(),
                        g_sensitivity: s.g_sensitivity_model(),
                        noise: NoiseSource::Given,
                    };
                    gyro_window_bias(&r.gyro, &means, &params_at, &centre, &cfg, s.gravity())
                }
            }
            .map_err(sensor_error)?;
            // δ = shift(F) − p(T_w), F = δ_used + centre.
            let mut fitted: Vec<f64> = bias_used.iter().zip(&centre).map(|(d, c)| d + c).collect();
            to_model.apply_values(&names, &mut fitted, first_axis);
            out.push(fitted.iter().zip(&p_w).map(|(f, p)| f - p).collect());
        }
        Ok(out)
    }
}

impl Windows<'_> {
    /// The group fitted to the corrected windows with its uncertainty through the
    /// corrections: D_w = ∂δ_w/∂c of every window by forward differences of
    /// [`Self::corrections`] (each coefficient moved by its u; δ is linear in c but for the
    /// play's width), then the model's covariance (T5 of `procedures::thermal::corrected`)
    /// and the held-out residuals with them. Costs one pass of corrections per coefficient.
    pub fn propagate(
        &self,
        mut group: ThermalGroupView,
        triad: Triad,
    ) -> Result<ThermalGroupView, RunError> {
        let model = &group.model;
        let base = self.corrections(model, triad)?;
        let p = model.coefficient_count().map_err(procedure)?;
        let n = model.parameters.len();
        let mut d = vec![DMatrix::<f64>::zeros(n, p); base.len()];
        for j in 0..p {
            let h = model.covariance[j][j].sqrt();
            let h = if h > 0.0 { h } else { 1e-12 };
            let moved = model.with_coefficient_moved(j, h).map_err(procedure)?;
            for (w, (m, b)) in self
                .corrections(&moved, triad)?
                .iter()
                .zip(&base)
                .enumerate()
            {
                for k in 0..n {
                    d[w][(k, j)] = (m[k] - b[k]) / h;
                }
            }
        }
        group.model =
            with_correction_jacobians(&group.model, &group.points, &d).map_err(procedure)?;
        group.held_out =
            verify_held_out_corrected(&group.model, &group.points, &d).map_err(procedure)?;
        Ok(group)
    }

    /// Per window and segment: T_eff − T_steady, how far the play's effective temperature
    /// (sensor `k`'s temperatures through the run, half-width `h_c`) is from where a steady
    /// ramp on the window's leg puts it (T ∓ h): 0 on a steady leg, up to ±2h just after a
    /// reversal (the dead band). The play starts where the block's direction before the
    /// ramp left it (T ∓ h; centred when that is unknown: at most h off then).
    fn dead_bands(&self, k: usize, h_c: f64) -> Vec<Vec<f64>> {
        let mut eff: Option<f64> = None;
        let start = self.start_direction;
        self.results
            .iter()
            .zip(&self.temperatures_c)
            .map(|(r, temps)| {
                temps
                    .iter()
                    .map(|t| {
                        let x = t[k];
                        let y = eff.map_or(x - start * h_c, |y| y.clamp(x - h_c, x + h_c));
                        eff = Some(y);
                        y - (x - 2.0 * r.leg.sign() * h_c)
                    })
                    .collect()
            })
            .collect()
    }
}

/// The play half-width h_T (°C) the model's hysteresis implies: a play makes heating minus
/// cooling h_k(T) = −2h_T·p_k'(T), so at T0 h_T is the weighted least-squares solution of
/// h_k0 = −2h_T·c_k1 over the parameters (weights 1/u(h_k0)²); 0 without a hysteresis term.
/// Never negative (a play lags).
pub fn play_half_width_c(model: &ThermalModel) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for p in &model.parameters {
        if let (Some(h), Some(&slope)) = (&p.hysteresis, p.coefficients.get(1))
            && h.u > 0.0
        {
            let w = 1.0 / (h.u * h.u);
            num += w * h.value * slope;
            den += w * slope * slope;
        }
    }
    if den > 0.0 {
        (-num / (2.0 * den)).max(0.0)
    } else {
        0.0
    }
}

/// Fits with no corrections, then corrects and refits until converged: `fit` builds the
/// group from per-window corrections (empty: none), `correct` computes them from a model.
/// Each pass moves the applied corrections by a step λ·(new − applied); λ starts at 1 and
/// halves whenever a pass moved more than the one before (a first model far off — a fast
/// ramp on a slow block — can overshoot). Returns the last group with the corrections its
/// points carry. Errors: the fit's, or no convergence within [`MAX_PASSES`] (the message
/// names the triad and how far the last pass moved: ramp slower).
pub fn iterate(
    what: &str,
    mut fit: impl FnMut(&[Vec<f64>]) -> Result<ThermalGroupView, RunError>,
    mut correct: impl FnMut(&ThermalModel) -> Result<Vec<Vec<f64>>, RunError>,
) -> Result<ThermalGroupView, RunError> {
    let mut applied: Vec<Vec<f64>> = Vec::new();
    let mut group = fit(&applied)?;
    let mut step = 1.0;
    let mut last_moved = f64::INFINITY;
    for _ in 0..MAX_PASSES {
        let next = correct(&group.model)?;
        let mut moved: f64 = 0.0;
        let stepped: Vec<Vec<f64>> = next
            .iter()
            .enumerate()
            .map(|(w, c)| {
                c.iter()
                    .enumerate()
                    .map(|(k, v)| {
                        let before = applied.get(w).map_or(0.0, |a| a[k]);
                        let u = group.points[w].covariance[k][k].sqrt();
                        moved = moved.max((v - before).abs() / u);
                        before + step * (v - before)
                    })
                    .collect()
            })
            .collect();
        if moved <= CONVERGED_FRACTION_OF_U {
            group.window_corrections = applied;
            return Ok(group);
        }
        if moved > last_moved {
            step *= 0.5;
        }
        last_moved = moved;
        applied = stepped;
        group = fit(&applied)?;
    }
    Err(RunError::BadData {
        step: super::model::STEP.into(),
        message: format!(
            "{what}: the ramp windows' corrections did not converge in {MAX_PASSES} passes \
             (the last moved {last_moved:.2} u): the parameters change too much through a \
             window for the model to follow; ramp slower"
        ),
    })
}
