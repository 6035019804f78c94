//! The ramp method's part of the thermal fit (model.rs module docs): the temperature
//! sensors against the probe at the ramp's soaks, and the windows' temperature indexes.

use strapcal_procedures::thermal::{
    Criterion, OrderChoice, ProbeFitConfig, ProbeModel, ProbePoint, fit_probe, one_point_probe,
};

use super::model::{STEP, Span, celsius_per_v, procedure};
use super::ramp::{RampResult, RampSoak};
use crate::config::Config;
use crate::station::error::RunError;
use crate::storage::SetpointView;

/// The sensors' calibration against the probe at a ramp's soaks: a fit from three distinct
/// temperatures on, else one point (module docs).
pub(super) fn ramp_probes(ramp: &RampResult, config: &Config) -> Result<Vec<ProbeModel>, RunError> {
    let t = &config.station.thermal;
    let mut distinct: Vec<f64> = Vec::new();
    for s in &ramp.soaks {
        if !distinct.iter().any(|d| (d - s.reading.probe_c).abs() < 1.0) {
            distinct.push(s.reading.probe_c);
        }
    }
    let first = ramp.soaks.first().ok_or_else(|| RunError::BadData {
        step: STEP.into(),
        message: "the ramp has no soak to compare the temperature sensors with the probe".into(),
    })?;
    // Every window lies between the path's ends (the self-heating and a margin beyond).
    let (lo, hi) = t
        .ramp_path_c
        .iter()
        .chain(ramp.soaks.iter().map(|s| &s.setpoint_c))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &p| {
            (a.min(p), b.max(p))
        });
    (0..2)
        .map(|k| {
            let point = |s: &RampSoak| ProbePoint {
                reading_v: s.reading.sensor_v[k],
                u_reading_v: s.reading.sensor_u_v[k],
                reference_c: s.reading.probe_c,
                u_reference_c: s.reading.probe_u_c,
            };
            if distinct.len() >= 3 {
                let points: Vec<ProbePoint> = ramp.soaks.iter().map(point).collect();
                let cfg = ProbeFitConfig {
                    order: if distinct.len() >= 4 {
                        OrderChoice::Select {
                            max_order: 2,
                            criterion: Criterion::Bic,
                        }
                    } else {
                        OrderChoice::Fixed(1)
                    },
                    margin_v: 5.0 * t.sensor_v_per_c.abs(),
                };
                fit_probe(&points, &cfg).map_err(procedure)
            } else {
                let reach_c = (hi - first.reading.probe_c)
                    .abs()
                    .max((lo - first.reading.probe_c).abs())
                    + 10.0;
                one_point_probe(
                    &point(first),
                    1.0 / t.sensor_v_per_c,
                    t.sensor_slope_u_rel,
                    reach_c * t.sensor_v_per_c.abs(),
                )
                .map_err(procedure)
            }
        })
        .collect()
}

/// The ramp's indexes (module docs): the readings' means with u from their scatter alone; no
/// shared offset. The index is only the label a window's estimate is fitted at: the
/// temperature path through the window enters the fit as the forward model of its drift
/// (window_drift.rs), so no bound on the path's curvature is added here.
pub(super) fn ramp_indexes(
    ramp: &RampResult,
    probes: &[ProbeModel],
) -> Result<(Vec<SetpointView>, [f64; 3]), RunError> {
    let n = ramp.windows.len();
    // Per window and model (accelerometers, gyros, board): (V, °C, noise-only u °C).
    let mut idx = vec![[(0.0, 0.0, 0.0); 3]; n];
    for (i, s) in ramp.windows.iter().enumerate() {
        for (k, row) in idx[i].iter_mut().enumerate() {
            let span = match k {
                2 => Span::new(&s.before, &s.between, 0),
                k => Span::new(&s.between, &s.after, k),
            };
            let probe = &probes[if k == 2 { 0 } else { k }];
            let (c, _) = probe.to_celsius(span.v, 0.0).map_err(procedure)?;
            let slope = celsius_per_v(probe, span.v)?.abs();
            *row = (span.v, c, slope * span.noise_v);
        }
    }
    let mut setpoints = Vec::with_capacity(n);
    for (i, s) in ramp.windows.iter().enumerate() {
        let u = |k: usize| idx[i][k].2;
        setpoints.push(SetpointView {
            setpoint_c: s.setpoint_c,
            held_out: s.held_out,
            leg: s.leg,
            soak_s: 0.0,
            probe_c: 0.5 * (s.between.probe_c + s.after.probe_c),
            sensor_v: [idx[i][0].0, idx[i][1].0],
            sensor_c: [idx[i][0].1, idx[i][1].1],
            sensor_u_c: [u(0), u(1)],
            board_v: idx[i][2].0,
            board_c: idx[i][2].1,
            board_u_c: u(2),
        });
    }
    Ok((setpoints, [0.0; 3]))
}
