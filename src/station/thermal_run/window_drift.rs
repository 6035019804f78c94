//! The ramp windows' sensor estimates and the parameters' change through each window
//! (`procedures::thermal::window`, W1), fitted forward with the thermal model.
//!
//! A window's palindrome cancels a change linear in time, not the curvature of p(T) over
//! the window's span nor a turn of the ramp inside it. So a window's estimate y_w is
//! modelled as p(T_w) + δ_w(c): δ_w, the window's bias from the model at every segment's
//! own temperature (the segment's mean reading of the accelerometers' or the gyros' sensor,
//! calibrated), is affine in the model's coefficients c for a given width of the play
//! (the heating/cooling hysteresis), δ_w = D_w·c + e_w, so the model is solved for directly
//! by generalized least squares on y = (X + D)·c + e ([`Windows::fit_forward`];
//! `procedures::thermal::corrected`, F1) — no correct-and-refit iteration, whose fixed
//! point is biased and whose covariance is not the estimator's. Only the play's width h is
//! iterated: held fixed in each fit, set to the fitted model's own, until the corrections
//! move by no more than [`CONVERGED_FRACTION_OF_U`] of their point's u (at most
//! [`MAX_PASSES`] fits). Held-out windows are predicted the same way, their δ_w's
//! dependence on c in their residuals' u. The corrections δ_w(ĉ) are stored with the group
//! ([`ThermalGroupView::window_corrections`]): the stored point is the window's own estimate
//! less its correction, the parameters at its index.

use nalgebra::{DMatrix, DVector};
use strapcal_procedures::sensor::{AccelFitConfig, GyroFitConfig, NoiseSource};
use strapcal_procedures::thermal::{
    HeldOutResidual, Leg, OrderChoice, ProbeModel, ThermalFitConfig, ThermalModel, ThermalPoint,
    accel_window_bias, fit_thermal, fit_thermal_forward, gyro_window_bias,
    verify_held_out_corrected,
};

use super::channel_shift::ChannelShift;
use super::model::procedure;
use super::ramp::RampSoak;
use super::setpoint::SetpointResult;
use crate::config::Config;
use crate::station::error::RunError;
use crate::storage::{SetpointView, ThermalGroupView};

/// Per window, δ_w = D_w·c + e_w: the Jacobians D_w and the offsets e_w.
type Linearized = (Vec<DMatrix<f64>>, Vec<Vec<f64>>);

/// Forward fits (one per play width) at most.
pub const MAX_PASSES: usize = 40;
/// The play width's iteration stops when the corrections move by no more than this fraction
/// of their point's standard uncertainty.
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
    /// The ramp's start soak: the block's temperature through it (nominal, °C) and each
    /// sensor's calibrated temperature at its end; none: the play starts centred.
    start: Option<(&'a [f64], [f64; 2])>,
    config: &'a Config,
}

impl<'a> Windows<'a> {
    /// The windows of `results` (indexed as `setpoints`), their segments' temperatures from
    /// the sensors' calibrations `probes`, the channel `group` (its points are the
    /// windows' channel sets) and the ramp's start soak (the path it took decides which
    /// side of its play the block was on). Errors: a segment without temperature readings,
    /// a start reading the sensors' calibration refuses.
    pub fn new(
        results: &'a [SetpointResult],
        setpoints: &'a [SetpointView],
        probes: &[ProbeModel],
        channels: &'a ThermalGroupView,
        start: Option<&'a RampSoak>,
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
        let start = match start {
            Some(soak) if !soak.trace_c.is_empty() => {
                let c = |k: usize| {
                    probes[k]
                        .to_celsius(soak.reading.sensor_v[k], 0.0)
                        .map(|(c, _)| c)
                        .map_err(procedure)
                };
                Some((&soak.trace_c[..], [c(0)?, c(1)?]))
            }
            _ => None,
        };
        Ok(Self {
            results,
            setpoints,
            temperatures_c,
            channels: &channels.model,
            used_channels: channels.points.iter().map(|p| &p.values[..]).collect(),
            start,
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
        h_c: f64,
    ) -> Result<Vec<Vec<f64>>, RunError> {
        let s = &self.config.station.sensors;
        let k = triad.sensor();
        let first_axis = 3 * k;
        let sensor_error = |e| RunError::Sensor {
            step: format!("{}: ramp window correction", super::model::STEP),
            source: e,
        };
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

/// A triad's model fitted forward (F1) to the ramp's windows.
pub struct ForwardFit {
    /// The model (without the parts shared by every point).
    pub model: ThermalModel,
    /// Every window's estimate less its correction δ(ĉ): the parameters at its index.
    pub points: Vec<ThermalPoint>,
    /// Per window, δ(ĉ) (W1).
    pub corrections: Vec<Vec<f64>>,
    /// The held-out windows against the model, the corrections' share included.
    pub held_out: Vec<HeldOutResidual>,
}

impl Windows<'_> {
    /// Fits `triad`'s model to the windows' own estimates `raw` (moved to the channel
    /// model's set, not corrected) by the forward model (F1 of
    /// `procedures::thermal::corrected`): y = (X + D)·c + e with δ(c) = D·c + e from
    /// [`Self::corrections`], exactly affine for a given play half-width h. With the orders
    /// selected (`config`), the columns are chosen on the windows corrected by the fit of
    /// the largest order first. h must be the fitted model's own ([`play_half_width_c`]):
    /// starting from 0, each fit holds h fixed, the next h is a secant step on
    /// g(h) = play(model(h)) − h (the first step to the model's own; never below 0), until
    /// the corrections at h and at the model's own h differ by no more than
    /// [`CONVERGED_FRACTION_OF_U`] of their point's u (at most [`MAX_PASSES`] fits). Errors:
    /// the fits', the corrections', or no convergence (named by the triad).
    pub fn fit_forward(
        &self,
        triad: Triad,
        raw: Vec<ThermalPoint>,
        config: &ThermalFitConfig,
    ) -> Result<ForwardFit, RunError> {
        let largest = ThermalFitConfig {
            order: OrderChoice::Fixed(match config.order {
                OrderChoice::Fixed(q) => q,
                OrderChoice::Select { max_order, .. } => max_order,
            }),
            ..config.clone()
        };
        let mut h_c = 0.0;
        let mut layout = fit_thermal(&raw, &largest).map_err(procedure)?;
        if matches!(config.order, OrderChoice::Select { .. }) {
            let (d, e) = self.linearize(&layout, triad, h_c)?;
            let model = fit_thermal_forward(&raw, &largest, &layout, &d, &e).map_err(procedure)?;
            let delta = self.corrections(&model, triad, h_c)?;
            layout = fit_thermal(&corrected(&raw, &delta), config).map_err(procedure)?;
        }
        let mut moved_u = f64::INFINITY;
        let mut last: Option<(f64, f64)> = None;
        for _ in 0..MAX_PASSES {
            let (d, e) = self.linearize(&layout, triad, h_c)?;
            let model = fit_thermal_forward(&raw, config, &layout, &d, &e).map_err(procedure)?;
            let delta = self.corrections(&model, triad, h_c)?;
            let next_h_c = play_half_width_c(&model);
            let next = self.corrections(&model, triad, next_h_c)?;
            moved_u = 0.0;
            for (w, pt) in raw.iter().enumerate() {
                for (k, (a, b)) in delta[w].iter().zip(&next[w]).enumerate() {
                    moved_u = moved_u.max((a - b).abs() / pt.covariance[k][k].sqrt());
                }
            }
            if moved_u <= CONVERGED_FRACTION_OF_U {
                let points = corrected(&raw, &delta);
                let held_out = verify_held_out_corrected(&model, &points, &d).map_err(procedure)?;
                return Ok(ForwardFit {
                    model,
                    points,
                    corrections: delta,
                    held_out,
                });
            }
            // The next width: the model's own, then the secant on g(h) = play(h) − h.
            let g = next_h_c - h_c;
            let step = match last {
                Some((h0, g0)) if (g - g0).abs() > 0.0 => -g * (h_c - h0) / (g - g0),
                _ => g,
            };
            last = Some((h_c, g));
            h_c = (h_c + step).max(0.0);
            layout = model;
        }
        Err(RunError::BadData {
            step: super::model::STEP.into(),
            message: format!(
                "{triad:?}: the play's width the ramp windows are corrected with did not \
                 settle in {MAX_PASSES} fits (the last moved the corrections by \
                 {moved_u:.2} u)"
            ),
        })
    }

    /// δ(c) = D·c + e for play half-width `h_c`: D_w = ∂δ_w/∂c by differences of
    /// [`Self::corrections`] (exact, δ being affine in c for a given h; each coefficient of
    /// `model` moved by its u), e_w = δ_w − D_w·c. Costs one pass of corrections per
    /// coefficient.
    fn linearize(
        &self,
        model: &ThermalModel,
        triad: Triad,
        h_c: f64,
    ) -> Result<Linearized, RunError> {
        let base = self.corrections(model, triad, h_c)?;
        let p = model.coefficient_count().map_err(procedure)?;
        let n = model.parameters.len();
        let mut d = vec![DMatrix::<f64>::zeros(n, p); base.len()];
        for j in 0..p {
            let h = model.covariance[j][j].sqrt();
            let h = if h > 0.0 { h } else { 1e-12 };
            let moved = model.with_coefficient_moved(j, h).map_err(procedure)?;
            for (w, (m, b)) in self
                .corrections(&moved, triad, h_c)?
                .iter()
                .zip(&base)
                .enumerate()
            {
                for k in 0..n {
                    d[w][(k, j)] = (m[k] - b[k]) / h;
                }
            }
        }
        let c = DVector::from_vec(model.coefficient_vector().map_err(procedure)?);
        let e = base
            .iter()
            .zip(&d)
            .map(|(b, d)| {
                let dc = d * &c;
                b.iter().zip(dc.iter()).map(|(b, x)| b - x).collect()
            })
            .collect();
        Ok((d, e))
    }

    /// Per window and segment: T_eff − T_steady, how far the play's effective temperature
    /// (sensor `k`'s temperatures through the run, half-width `h_c`) is from where a steady
    /// ramp on the window's leg puts it (T ∓ h): 0 on a steady leg, up to ±2h just after a
    /// reversal (the dead band). The play starts where the ramp's start soak left it
    /// ([`play_after`] over the soak's path, from the temperature the soak ended at); with
    /// no start soak, centred on the first segment (at most h off).
    fn dead_bands(&self, k: usize, h_c: f64) -> Vec<Vec<f64>> {
        let mut eff: Option<f64> = self
            .start
            .map(|(trace, at_c)| at_c[k] + play_after(trace, h_c));
        self.results
            .iter()
            .zip(&self.temperatures_c)
            .map(|(r, temps)| {
                temps
                    .iter()
                    .map(|t| {
                        let x = t[k];
                        let y = eff.map_or(x, |y| y.clamp(x - h_c, x + h_c));
                        eff = Some(y);
                        y - (x - 2.0 * r.leg.sign() * h_c)
                    })
                    .collect()
            })
            .collect()
    }
}

/// Where a play of half-width `h_c` ends after the path `trace_c`, relative to the path's
/// last temperature (−h_c…+h_c): started centred on the first (the block's history before
/// the soak is unknown; it sat at rest), then y ← clamp(y, x − h, x + h) at every step, as
/// the block's play follows its temperature. A soak approached from below by more than 2h
/// leaves −h (the block's parameters lag below its temperature), from above +h; one that
/// barely moved leaves the play where it was, whatever the sign of its last rate.
pub fn play_after(trace_c: &[f64], h_c: f64) -> f64 {
    let Some((&first, rest)) = trace_c.split_first() else {
        return 0.0;
    };
    let mut y = first;
    for &x in rest {
        y = y.clamp(x - h_c, x + h_c);
    }
    y - trace_c.last().copied().unwrap_or(first)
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

/// The windows' estimates less their corrections.
fn corrected(raw: &[ThermalPoint], delta: &[Vec<f64>]) -> Vec<ThermalPoint> {
    raw.iter()
        .zip(delta)
        .map(|(p, c)| ThermalPoint {
            values: p.values.iter().zip(c).map(|(v, c)| v - c).collect(),
            ..p.clone()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::play_after;

    /// The play after a soak follows the soak's path, not the sign of its last rate: an
    /// approach from below by more than 2h leaves −h whatever the noise on the flat end
    /// does; a path that never moved by h leaves it centred.
    #[test]
    fn the_play_after_a_soak_follows_its_path() {
        let h = 0.05;
        // An exponential approach from 20 to 25 °C, its flat end jittered by ±1 mK.
        let approach: Vec<f64> = (0..400)
            .map(|i| {
                let jitter = if i % 2 == 0 { 1e-3 } else { -1e-3 };
                25.0 - 5.0 * (-(i as f64) / 40.0).exp() + jitter
            })
            .collect();
        assert!((play_after(&approach, h) + h).abs() < 2e-3);
        let down: Vec<f64> = approach.iter().map(|t| 50.0 - t).collect();
        assert!((play_after(&down, h) - h).abs() < 2e-3);
        // A block that sat at its soak temperature: centred, whatever its last step did.
        let flat: Vec<f64> = (0..400).map(|i| 25.0 + 1e-3 * (i % 3) as f64).collect();
        assert!(play_after(&flat, h).abs() < 3e-3);
        // No play, no path.
        assert_eq!(play_after(&approach, 0.0), 0.0);
        assert_eq!(play_after(&[], h), 0.0);
    }
}
