//! From the setpoints' estimates to the thermal set: the temperature sensors calibrated
//! against the chamber's probe, one point per setpoint and model, the fits
//! (`procedures::thermal`), the held-out verification.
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
//!   drift over the calibration at the setpoint (uniform, range/√12). The probe calibration's
//!   own uncertainty is not in it: the model is indexed by the same calibrated sensor that
//!   compensates with it, so a calibration error shifts fit and use alike.

use nalgebra::DMatrix;
use strapcal_procedures::ChannelEstimate;
use strapcal_procedures::thermal::{
    Criterion, Leg, OrderChoice, ParameterName, ProbeFitConfig, ProbeModel, ProbePoint,
    ThermalFitConfig, ThermalPoint, fit_probe, fit_thermal, verify_held_out,
};

use super::channels::MonitorChannels;
use super::setpoint::SetpointResult;
use crate::config::{Config, OrderCriterion};
use crate::station::error::RunError;
use crate::storage::{
    SetpointView, THERMAL_SET_VERSION, TemperatureSensorView, ThermalGroupView, ThermalSetView,
};

const STEP: &str = "thermal fit";

fn procedure(e: strapcal_procedures::ProcedureError) -> RunError {
    RunError::procedure(STEP)(e)
}

/// The thermal set of the setpoints `results` (in visiting order).
pub fn thermal_set(
    results: &[SetpointResult],
    channel_names: &[String],
    monitor: &MonitorChannels,
    config: &Config,
) -> Result<ThermalSetView, RunError> {
    let t = &config.station.thermal;
    let reference = config.reference();
    let r = reference.u_v / reference.value_v.abs();

    // 1. The temperature sensors against the probe (every setpoint, held out or not: the
    // probe is the reference there too).
    let probes: Vec<ProbeModel> = (0..2)
        .map(|k| {
            let points: Vec<ProbePoint> = results
                .iter()
                .map(|s| ProbePoint {
                    reading_v: 0.5 * (s.before.sensor_v[k] + s.after.sensor_v[k]),
                    u_reading_v: reading_u_v(s, k),
                    reference_c: 0.5 * (s.before.probe_c + s.after.probe_c),
                    u_reference_c: s.before.probe_u_c.max(s.after.probe_u_c),
                })
                .collect();
            fit_probe(&points, &ProbeFitConfig::default()).map_err(procedure)
        })
        .collect::<Result<_, _>>()?;

    // 2. Each setpoint's indexing temperatures.
    let mut setpoints = Vec::with_capacity(results.len());
    for s in results {
        let mut sensor_c = [0.0; 2];
        let mut sensor_u_c = [0.0; 2];
        for k in 0..2 {
            let v = 0.5 * (s.before.sensor_v[k] + s.after.sensor_v[k]);
            let (c, _) = probes[k].to_celsius(v, 0.0).map_err(procedure)?;
            let slope = celsius_per_v(&probes[k], v)?;
            sensor_c[k] = c;
            sensor_u_c[k] = slope.abs() * reading_u_v(s, k);
        }
        setpoints.push(SetpointView {
            setpoint_c: s.setpoint_c,
            held_out: s.held_out,
            soak_s: s.soaked.soak_s,
            probe_c: 0.5 * (s.before.probe_c + s.after.probe_c),
            sensor_c,
            sensor_u_c,
        });
    }

    // 3. The three models.
    let order = match t.order_criterion {
        OrderCriterion::Bic => Criterion::Bic,
        OrderCriterion::LeaveOneOut => Criterion::LeaveOneTemperatureOut,
    };
    let order = OrderChoice::Select {
        max_order: t.max_order,
        criterion: order,
    };
    let fit = |names: Vec<ParameterName>,
               points: Vec<ThermalPoint>,
               common: DMatrix<f64>,
               indexed_by: String| {
        let cfg = ThermalFitConfig {
            t0_c: t.t0_c,
            order,
            parameters: names,
            margin_c: 0.0,
        };
        let model = fit_thermal(&points, &cfg).map_err(procedure)?;
        let held_out = verify_held_out(&model, &points).map_err(procedure)?;
        let model = model
            .with_shared_covariance(rows(&common))
            .map_err(procedure)?;
        Ok::<_, RunError>(ThermalGroupView {
            indexed_by,
            model,
            points,
            held_out,
        })
    };
    let point = |s: &SetpointResult, k: usize, values: Vec<f64>, cov: DMatrix<f64>| ThermalPoint {
        temperature_c: setpoints_c(&setpoints, s, k),
        u_temperature_c: setpoints_u(&setpoints, s, k),
        values,
        covariance: rows(&cov),
        leg: Leg::Soak,
        held_out: s.held_out,
    };
    let [t_accel, t_gyro] = &monitor.temperature_names;

    let accel_names = names(
        results[0]
            .accel
            .parameters
            .iter()
            .map(|p| (&p.name, p.unit)),
    );
    let accel_points = results
        .iter()
        .map(|s| {
            let p: Vec<f64> = s.accel.parameters.iter().map(|p| p.value).collect();
            let cov = &s.accel.covariance - shared(&p, r);
            point(s, 0, p, cov)
        })
        .collect();
    let p0: Vec<f64> = results[0]
        .accel
        .parameters
        .iter()
        .map(|p| p.value)
        .collect();
    let accelerometer = fit(
        accel_names,
        accel_points,
        shared(&p0, r),
        format!("{t_accel} (accelerometers), calibrated against the chamber's probe"),
    )?;

    let gyro_names = names(results[0].gyro.parameters.iter().map(|p| (&p.name, p.unit)));
    let gyro_points = results
        .iter()
        .map(|s| {
            let p: Vec<f64> = s.gyro.parameters.iter().map(|p| p.value).collect();
            let cov = &s.gyro.covariance - shared(&p, r);
            point(s, 1, p, cov)
        })
        .collect();
    let p0: Vec<f64> = results[0].gyro.parameters.iter().map(|p| p.value).collect();
    let gyro = fit(
        gyro_names,
        gyro_points,
        shared(&p0, r),
        format!("{t_gyro} (gyros), calibrated against the chamber's probe"),
    )?;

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
        .map(|s| {
            let (p, cov) = channel_point(&s.channels, reference);
            point(s, 0, p, cov)
        })
        .collect();
    let channels = fit(
        channel_names_units,
        channel_points,
        channel_common(&results[0].channels, r),
        format!("{t_accel} (board), calibrated against the chamber's probe"),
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
        method: "soak".into(),
        t0_c: t.t0_c,
        range_c,
        setpoints,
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

/// A setpoint's reading uncertainty of temperature sensor `k`, V: the means' scatter and the
/// drift between before and after (uniform over it).
fn reading_u_v(s: &SetpointResult, k: usize) -> f64 {
    let noise = 0.5 * s.before.sensor_u_v[k].hypot(s.after.sensor_u_v[k]);
    let drift = (s.after.sensor_v[k] - s.before.sensor_v[k]).abs() / 12f64.sqrt();
    noise.hypot(drift)
}

/// d(°C)/dV of a probe model at `v` (central difference over 1 mV).
fn celsius_per_v(model: &ProbeModel, v: f64) -> Result<f64, RunError> {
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

fn setpoints_c(views: &[SetpointView], s: &SetpointResult, k: usize) -> f64 {
    views
        .iter()
        .find(|v| v.setpoint_c == s.setpoint_c)
        .map_or(f64::NAN, |v| v.sensor_c[k])
}

fn setpoints_u(views: &[SetpointView], s: &SetpointResult, k: usize) -> f64 {
    views
        .iter()
        .find(|v| v.setpoint_c == s.setpoint_c)
        .map_or(f64::NAN, |v| v.sensor_u_c[k])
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
