//! From the windows' estimates to the thermal set: the temperature sensors calibrated
//! against the chamber's probe, one point per window (soaked setpoint or ramp window) and
//! model, the fits (`procedures::thermal`), the held-out verification.
//!
//! The ramp method differs in two places. Its probe comparisons are its soaks (a ramp
//! window's air is not the block's temperature): three or more soak temperatures fit the
//! sensors' transfer, fewer give a one-point calibration (offset at the first soak, nominal
//! slope ± `sensor_slope_u_rel`). And its windows' temperature index is the mean of the
//! readings around the palindromic sensor run (around the channel calibration for the
//! channel model), which a drift linear in time leaves exact: the index's u is the reading
//! scatter; there is no shared drift offset. The temperature path through a window (its
//! curvature, a turn of the ramp inside it) is not put on the index: the window's estimate
//! is fitted as what the model predicts for the whole window. Its windows' sensor estimates
//! are first moved to the channel set at their own temperature ([`super::channel_shift`]),
//! then fitted forward: y_w = p(T_w) + δ_w(c), the parameters' change through the window
//! ([`super::window_drift`], W1) written as a function of the coefficients the fit solves
//! for (`procedures::thermal::corrected`, F1).
//!
//! Uncertainty bookkeeping (docs/thermal.md, "What the uncertainty holds"):
//!
//! - A point's covariance is its setpoint's estimate covariance *without* the part every
//!   setpoint shares, the reference standard's relative uncertainty r = u(U_ref)/U_ref: it
//!   scales every gain, hence every scale-factor row, by the same (1 + δ) at every
//!   temperature. That part, r²·p·pᵀ, is the models' shared covariance
//!   (`ThermalModel::with_shared_covariance`): in every evaluation, not in the held-out
//!   residuals (it cancels between point and model).
//! - A point's temperature uncertainty is the temperature sensor's reading noise and its
//!   drift over its part of the calibration (uniform, range/√12): the sensor models are
//!   indexed by the readings around the sensor calibration, the channel model by those
//!   around the channel calibration. Because the block drifts the same way during every
//!   calibration, that offset is also shared: the models' shared temperature uncertainty is
//!   the RMS over the fitted setpoints of half the drift, in every evaluation as J·Jᵀ·u²
//!   (`ThermalModel::with_shared_temperature_u`). The probe calibration's own uncertainty is
//!   not in it: the model is indexed by the same calibrated sensor that compensates with it,
//!   so a calibration error shifts fit and use alike.

use nalgebra::DMatrix;
use strapcal_procedures::ChannelEstimate;
use strapcal_procedures::thermal::{
    Criterion, OrderChoice, ParameterName, ProbeFitConfig, ProbeModel, ProbePoint,
    ThermalFitConfig, ThermalModel, ThermalPoint, fit_probe, fit_thermal, verify_held_out,
};

use super::channel_shift::ChannelShift;
use super::channels::MonitorChannels;
use super::ramp::{RampResult, RampSoak};
use super::ramp_model;
use super::setpoint::{SetpointResult, TemperatureReading};
use super::window_drift::{self, Triad};
use crate::config::{Config, OrderCriterion};
use crate::station::error::RunError;
use crate::storage::{
    ProbeSoakView, SetpointView, THERMAL_SET_VERSION, TemperatureSensorView, ThermalGroupView,
    ThermalSetView,
};

/// What a thermal run measured, by method.
pub enum Measured<'a> {
    /// The soaked setpoints, in visiting order.
    Soak(&'a [SetpointResult]),
    /// The ramp's windows and soaks.
    Ramp(&'a RampResult),
}

pub(super) const STEP: &str = "thermal fit";

pub(super) fn procedure(e: strapcal_procedures::ProcedureError) -> RunError {
    RunError::procedure(STEP)(e)
}

/// The thermal set of what a run measured.
pub fn thermal_set(
    measured: Measured<'_>,
    channel_names: &[String],
    monitor: &MonitorChannels,
    config: &Config,
) -> Result<ThermalSetView, RunError> {
    let reference = config.reference();
    let r = reference.u_v / reference.value_v.abs();
    let (results, ramp) = match measured {
        Measured::Soak(results) => (results, None),
        Measured::Ramp(ramp) => (&ramp.windows[..], Some(ramp)),
    };
    if results.is_empty() {
        return Err(RunError::BadData {
            step: STEP.into(),
            message: "no calibration window to fit".into(),
        });
    }

    // 1. The temperature sensors against the probe: at every setpoint (held out or not: the
    // probe is the reference there too), over the sensor calibration's span; on a ramp at
    // its soaks.
    let probes: Vec<ProbeModel> = match ramp {
        Some(ramp) => ramp_model::ramp_probes(ramp, config)?,
        None => soak_probes(results, config)?,
    };

    // 2. Each window's indexing temperatures: the sensor models over the sensor
    // calibration (between → after), the channel model over the channel calibration
    // (before → between), each with its drift (soak) or curvature (ramp) there.
    let (setpoints, shared_u_c) = match ramp {
        None => soak_indexes(results, &probes)?,
        Some(ramp) => ramp_model::ramp_indexes(ramp, &probes)?,
    };
    let probe_soaks = ramp.map_or_else(Vec::new, |ramp| {
        ramp.soaks
            .iter()
            .map(|s| ProbeSoakView {
                setpoint_c: s.setpoint_c,
                soak_s: s.soak_s,
                sensor_v: s.reading.sensor_v,
                probe_c: s.reading.probe_c,
                probe_u_c: s.reading.probe_u_c,
            })
            .collect()
    });
    fit_models(
        results,
        setpoints,
        probe_soaks,
        shared_u_c,
        probes,
        // Where the block's play was as the ramp began: its start soak.
        ramp.map(|r| r.soaks.first()),
        channel_names,
        monitor,
        config,
        r,
    )
}

/// The sensors' calibration against the probe at the soaked setpoints.
fn soak_probes(results: &[SetpointResult], config: &Config) -> Result<Vec<ProbeModel>, RunError> {
    (0..2)
        .map(|k| {
            let points: Vec<ProbePoint> = results
                .iter()
                .map(|s| {
                    let span = Span::new(&s.between, &s.after, k);
                    ProbePoint {
                        reading_v: span.v,
                        u_reading_v: span.u_v(),
                        reference_c: 0.5 * (s.between.probe_c + s.after.probe_c),
                        u_reference_c: s.between.probe_u_c.max(s.after.probe_u_c),
                    }
                })
                .collect();
            // A sensor's transfer may be curved (a quadratic term): BIC chooses 1 or 2.
            let cfg = ProbeFitConfig {
                order: OrderChoice::Select {
                    max_order: 2,
                    criterion: Criterion::Bic,
                },
                // Readings over the channel calibration (and rounding) may sit a little
                // outside the sensor spans the probe was compared over: 1 °C nominal.
                margin_v: config.station.thermal.sensor_v_per_c,
            };
            fit_probe(&points, &cfg).map_err(procedure)
        })
        .collect()
}

/// The soak method's indexes and the shared drift offset's u per model (accelerometers,
/// gyros, board).
fn soak_indexes(
    results: &[SetpointResult],
    probes: &[ProbeModel],
) -> Result<(Vec<SetpointView>, [f64; 3]), RunError> {
    let mut setpoints = Vec::with_capacity(results.len());
    let mut drift_u2 = [Vec::new(), Vec::new(), Vec::new()];
    for s in results {
        let mut sensor_v = [0.0; 2];
        let mut sensor_c = [0.0; 2];
        let mut sensor_u_c = [0.0; 2];
        for k in 0..2 {
            let span = Span::new(&s.between, &s.after, k);
            let (c, u, drift) = span.celsius(&probes[k])?;
            (sensor_v[k], sensor_c[k], sensor_u_c[k]) = (span.v, c, u);
            if !s.held_out {
                drift_u2[k].push(drift * drift);
            }
        }
        let board = Span::new(&s.before, &s.between, 0);
        let (board_c, board_u_c, drift) = board.celsius(&probes[0])?;
        if !s.held_out {
            drift_u2[2].push(drift * drift);
        }
        setpoints.push(SetpointView {
            setpoint_c: s.setpoint_c,
            held_out: s.held_out,
            leg: s.leg,
            soak_s: s.soak_s,
            probe_c: 0.5 * (s.between.probe_c + s.after.probe_c),
            sensor_v,
            sensor_c,
            sensor_u_c,
            board_v: board.v,
            board_c,
            board_u_c,
        });
    }
    // The drift over each calibration, as a temperature offset shared by the setpoints: the
    // block drifts the same way during each (every setpoint but the first is approached
    // from below) and each parameter is measured by its own part of the steps (the gyro
    // scale factors by the rate steps at the end), so the estimates all sit off their mean
    // reading alike, by up to half the drift. Its u: the RMS over the fitted setpoints of
    // half the drift (accelerometers, gyros, board) — the bound taken as the standard
    // uncertainty, since the sign is the same every time.
    let shared_u_c = drift_u2.map(|d| (d.iter().sum::<f64>() / d.len().max(1) as f64).sqrt());
    Ok((setpoints, shared_u_c))
}

/// Step 3: the three models over the windows' indexes.
#[allow(clippy::too_many_arguments)]
fn fit_models(
    results: &[SetpointResult],
    setpoints: Vec<SetpointView>,
    probe_soaks: Vec<ProbeSoakView>,
    shared_u_c: [f64; 3],
    probes: Vec<ProbeModel>,
    // Some on a ramp, with its start soak if it had one.
    ramp_start: Option<Option<&RampSoak>>,
    channel_names: &[String],
    monitor: &MonitorChannels,
    config: &Config,
    r: f64,
) -> Result<ThermalSetView, RunError> {
    let is_ramp = ramp_start.is_some();
    let t = &config.station.thermal;
    let reference = config.reference();
    let select = |criterion| OrderChoice::Select {
        max_order: t.max_order,
        criterion,
    };
    let order = match t.order_criterion {
        OrderCriterion::Bic => select(Criterion::Bic),
        OrderCriterion::LeaveOneOut => select(Criterion::LeaveOneTemperatureOut),
        OrderCriterion::Fixed => OrderChoice::Fixed(t.max_order),
    };
    let config_for = |names: Vec<ParameterName>| ThermalFitConfig {
        t0_c: t.t0_c,
        order,
        parameters: names,
        margin_c: 0.0,
    };
    // The parts common to every point, which the fit cannot see.
    let with_shared = |model: ThermalModel, common: DMatrix<f64>, sensor: usize| {
        model
            .with_shared_covariance(rows(&common))
            .and_then(|m| m.with_shared_temperature_u(shared_u_c[sensor]))
            .map_err(procedure)
    };
    let fit = |names: Vec<ParameterName>,
               points: Vec<ThermalPoint>,
               common: DMatrix<f64>,
               sensor: usize,
               indexed_by: String| {
        let model = fit_thermal(&points, &config_for(names)).map_err(procedure)?;
        let held_out = verify_held_out(&model, &points).map_err(procedure)?;
        Ok::<_, RunError>(ThermalGroupView {
            indexed_by,
            model: with_shared(model, common, sensor)?,
            points,
            held_out,
            window_corrections: Vec::new(),
        })
    };
    let point = |i: usize, k: usize, values: Vec<f64>, cov: DMatrix<f64>| ThermalPoint {
        temperature_c: index_of(&setpoints[i], k).0,
        u_temperature_c: index_of(&setpoints[i], k).1,
        values,
        covariance: rows(&cov),
        leg: results[i].leg,
        held_out: results[i].held_out,
    };
    let [t_accel, t_gyro] = &monitor.temperature_names;

    let mut channel_names_units = Vec::new();
    for name in channel_names {
        channel_names_units.push(ParameterName {
            name: format!("{name}.offset_v"),
            unit: "V".into(),
        });
        channel_names_units.push(ParameterName {
            name: format!("{name}.gain"),
            unit: "1".into(),
        });
    }
    let channel_points = results
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let (p, cov) = channel_point(&s.channels, reference);
            point(i, 2, p, cov)
        })
        .collect();
    let channels = fit(
        channel_names_units,
        channel_points,
        channel_common(&results[0].channels, r),
        2,
        format!("{t_accel} (board), calibrated against the chamber's probe"),
    )?;

    // The ramp's windows: each sensor estimate moved to the channel set at its own
    // temperature (channel_shift.rs); both triads were measured at the accelerometers'
    // sensor's span.
    let shifts: Vec<Option<ChannelShift>> = setpoints
        .iter()
        .zip(&channels.points)
        .map(|(v, used)| {
            is_ramp
                .then(|| {
                    ChannelShift::to_model(&channels.model, config, &used.values, v.sensor_c[0])
                })
                .transpose()
        })
        .collect::<Result<_, _>>()?;

    // Each window's estimate: shifted to the model's channel set (ramp), less the shared
    // part; a ramp's is fitted forward with its correction (window_drift.rs).
    let estimate_points = |k: usize| -> Vec<ThermalPoint> {
        results
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (params, mut own, shift_from) = match k {
                    0 => (&s.accel.parameters, s.accel.covariance.clone(), 0),
                    _ => (&s.gyro.parameters, s.gyro.covariance.clone(), 3),
                };
                let mut p: Vec<f64> = params.iter().map(|p| p.value).collect();
                if let Some(shift) = &shifts[i] {
                    let names: Vec<&str> = params.iter().map(|p| p.name.as_str()).collect();
                    shift.apply(&names, &mut p, &mut own, shift_from);
                }
                // The shared part is the reference's share of what the window measured.
                let cov = own - shared(&p, r);
                point(i, k, p, cov)
            })
            .collect()
    };
    let windows = if is_ramp {
        Some(window_drift::Windows::new(
            results,
            &setpoints,
            &probes,
            &channels,
            ramp_start.flatten(),
            config,
        )?)
    } else {
        None
    };
    let group = |k: usize, triad: Triad, names: Vec<ParameterName>, p0: Vec<f64>, label: String| {
        let Some(w) = &windows else {
            return fit(names, estimate_points(k), shared(&p0, r), k, label);
        };
        let fitted = w.fit_forward(triad, estimate_points(k), &config_for(names))?;
        Ok(ThermalGroupView {
            indexed_by: label,
            model: with_shared(fitted.model, shared(&p0, r), k)?,
            points: fitted.points,
            held_out: fitted.held_out,
            window_corrections: fitted.corrections,
        })
    };

    let accel_names = names(
        results[0]
            .accel
            .parameters
            .iter()
            .map(|p| (&p.name, p.unit)),
    );
    let p0: Vec<f64> = results[0]
        .accel
        .parameters
        .iter()
        .map(|p| p.value)
        .collect();
    let accelerometer = group(
        0,
        Triad::Accelerometers,
        accel_names,
        p0,
        format!("{t_accel} (accelerometers), calibrated against the chamber's probe"),
    )?;

    let gyro_names = names(results[0].gyro.parameters.iter().map(|p| (&p.name, p.unit)));
    let p0: Vec<f64> = results[0].gyro.parameters.iter().map(|p| p.value).collect();
    let gyro = group(
        1,
        Triad::Gyros,
        gyro_names,
        p0,
        format!("{t_gyro} (gyros), calibrated against the chamber's probe"),
    )?;

    let range_c = [
        accelerometer.model.range_c[0]
            .max(gyro.model.range_c[0])
            .max(channels.model.range_c[0]),
        accelerometer.model.range_c[1]
            .min(gyro.model.range_c[1])
            .min(channels.model.range_c[1]),
    ];
    Ok(ThermalSetView {
        version: THERMAL_SET_VERSION,
        method: if is_ramp { "ramp" } else { "soak" }.into(),
        t0_c: t.t0_c,
        range_c,
        setpoints,
        probe_soaks,
        temperature_sensors: vec![
            TemperatureSensorView {
                channel: t_accel.clone(),
                role: "accelerometers".into(),
                calibration: probes[0].clone(),
            },
            TemperatureSensorView {
                channel: t_gyro.clone(),
                role: "gyros".into(),
                calibration: probes[1].clone(),
            },
        ],
        accelerometer,
        gyro,
        channels,
        reference_u_rel: r,
    })
}

/// Two readings of temperature sensor `k` around one part of a setpoint's calibration.
pub(super) struct Span {
    /// Their mean, V.
    pub(super) v: f64,
    /// The means' scatter, combined, V.
    pub(super) noise_v: f64,
    /// The drift from one to the other, V.
    drift_v: f64,
}

impl Span {
    pub(super) fn new(a: &TemperatureReading, b: &TemperatureReading, k: usize) -> Self {
        Self {
            v: 0.5 * (a.sensor_v[k] + b.sensor_v[k]),
            noise_v: 0.5 * a.sensor_u_v[k].hypot(b.sensor_u_v[k]),
            drift_v: b.sensor_v[k] - a.sensor_v[k],
        }
    }

    /// The reading's u, V: the scatter and the drift (uniform over it, /√12).
    fn u_v(&self) -> f64 {
        self.noise_v.hypot(self.drift_v.abs() / 12f64.sqrt())
    }

    /// The calibrated temperature, its u (°C) and half the drift (°C): how far off the mean
    /// reading the part of the calibration that measured a parameter may have been.
    fn celsius(&self, probe: &ProbeModel) -> Result<(f64, f64, f64), RunError> {
        let (c, _) = probe.to_celsius(self.v, 0.0).map_err(procedure)?;
        let slope = celsius_per_v(probe, self.v)?.abs();
        Ok((c, slope * self.u_v(), slope * self.drift_v.abs() / 2.0))
    }
}

/// d(°C)/dV of a probe model at `v` (central difference over 1 mV).
pub(super) fn celsius_per_v(model: &ProbeModel, v: f64) -> Result<f64, RunError> {
    let h = 1e-3;
    let lo = model
        .to_celsius(v - h, 0.0)
        .or_else(|_| model.to_celsius(v, 0.0));
    let hi = model
        .to_celsius(v + h, 0.0)
        .or_else(|_| model.to_celsius(v, 0.0));
    let (lo, hi) = (lo.map_err(procedure)?.0, hi.map_err(procedure)?.0);
    let span = if (hi - lo).abs() > 0.0 { 2.0 * h } else { h };
    Ok((hi - lo) / span)
}

/// The index (k = 0 accelerometers, 1 gyros, 2 board) of a window and its u, °C.
fn index_of(v: &SetpointView, k: usize) -> (f64, f64) {
    match k {
        2 => (v.board_c, v.board_u_c),
        k => (v.sensor_c[k], v.sensor_u_c[k]),
    }
}

fn names<'a>(params: impl Iterator<Item = (&'a String, &'a str)>) -> Vec<ParameterName> {
    params
        .map(|(name, unit)| ParameterName {
            name: name.clone(),
            unit: unit.to_owned(),
        })
        .collect()
}

/// r²·p·pᵀ: the reference standard's share of a triad estimate's covariance (every
/// parameter of row i scales with gain i; the gains share r).
fn shared(p: &[f64], r: f64) -> DMatrix<f64> {
    let n = p.len();
    DMatrix::from_fn(n, n, |i, j| r * r * p[i] * p[j])
}

/// A setpoint's channel point: (offset, gain) per channel, the gains' reference share left
/// out (it is common to every setpoint).
fn channel_point(
    channels: &[ChannelEstimate],
    reference: strapcal_procedures::Reference,
) -> (Vec<f64>, DMatrix<f64>) {
    let n = 2 * channels.len();
    let mut values = Vec::with_capacity(n);
    let mut cov = DMatrix::zeros(n, n);
    for (i, c) in channels.iter().enumerate() {
        values.push(c.offset_v);
        values.push(c.gain);
        let (o, g) = (2 * i, 2 * i + 1);
        cov[(o, o)] = c.offset_u_v * c.offset_u_v;
        let og = c.offset_gain_covariance(reference);
        cov[(o, g)] = og;
        cov[(g, o)] = og;
        // What is left of u(g) without the reference's share, kept positive definite.
        let own = (c.gain_u * c.gain_u - c.gain_u_reference * c.gain_u_reference)
            .max(og * og / cov[(o, o)].max(f64::MIN_POSITIVE) * (1.0 + 1e-9));
        cov[(g, g)] = own;
    }
    (values, cov)
}

/// The channels' shared part: every gain scales with the reference, r²·g_i·g_j.
fn channel_common(channels: &[ChannelEstimate], r: f64) -> DMatrix<f64> {
    let n = 2 * channels.len();
    DMatrix::from_fn(n, n, |a, b| {
        if a % 2 == 1 && b % 2 == 1 {
            r * r * channels[a / 2].gain * channels[b / 2].gain
        } else {
            0.0
        }
    })
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
        .collect()
}
