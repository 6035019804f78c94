//! A noise run's IEEE 952 terms in the units a navigation engineer reads (issue 15, point 4):
//! the volts terms of `procedures::allan` divided by the channel's sensitivity in volts per
//! sensor unit, from the device's current sensor set and the channel set it was fitted
//! against, then scaled to °/√h, °/h, µg, … .
//!
//! Why here: the conversion needs the stored sets (storage) and serves the JSON, the page
//! and `strapcal noise` alike, so it lives once, between storage and its three readers.
//!
//! The chain (method notes §3; `station::sensor_run` for the readings, `storage::sensor_model`
//! for the models). A noise recording is in nominal volts (code · full_scale_v / 2^(bits−1)),
//! not corrected by any channel set, like the readings the sensor fits were made from:
//!
//! ```text
//!     r_i = (v_i − o_i)/g_i · c          (channel set: offset o_i, gain g_i; c nominal, SI/V)
//!     r_i = S_ii·a_i + Σ_j≠i S_ij·a_j + b_i   (accelerometers: S; gyros: M, plus G·a)
//!  ⇒  s_i = ∂v_i/∂a_i = g_i·S_ii / c     (V per m/s², V per rad/s)
//! ```
//!
//! with c = g_unit/(V/g) (m/s² per V) or (π/180)/(V/(°/s)) (rad/s per V) from the `[sensors]`
//! configuration of the run that fitted the sensor set (stored with the run), g_i of the
//! channel set that fit used (`SensorSetView::channel_set_id`; 1 if it used none) and S_ii
//! the sensor set's diagonal scale factor. The misalignments change a channel's own-axis
//! sensitivity only in second order (< 10⁻⁶ at 1 mrad), so they are left out. A term x in a
//! volts unit is x/s_i in the SI unit, then in the display unit by the functions below
//! (√h = 60 √s, 1 h = 3600 s, 1 rad = 180/π °, g = 9.80665 m/s²):
//!
//! ```text
//!     gyro    Q  rad          · (180/π)·3600           → arcsec
//!             N  rad/s/√Hz    · (180/π)·60             → °/√h     (angle random walk)
//!             B  rad/s        · (180/π)·3600           → °/h
//!             K  rad/s/√s     · (180/π)·3600·60        → °/h/√h
//!             R  rad/s²       · (180/π)·3600²          → °/h²
//!     accel   Q  m/s²·s       · 1                      → m/s
//!             N  m/s²/√Hz     · 60                     → m/s/√h   (velocity random walk)
//!             B  m/s²         · 10⁶/9.80665            → µg
//!             K  m/s²/√s      · 10⁶/9.80665 · 60       → µg/√h
//!             R  m/s³         · 10⁶/9.80665 · 3600     → µg/h
//! ```
//!
//! Uncertainty (GUM 5.1.6, relative uncertainties of a quotient in quadrature):
//! u(x/s)/(x/s) = √((u(x)/x)² + (u(S_ii)/S_ii)²). u(S_ii) already holds the channel gain's
//! share (`procedures::sensor::channel_errors`); in the product g_i·S_ii that share cancels
//! (S_ii absorbs 1/g_i), so u(g_i) is not added again and u(S_ii) alone slightly overstates
//! u(s_i). The nominal scale c is a defined constant (no uncertainty).

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};
use strapcal_drivers::SerialNumber;

use crate::config::{Config, SensorsConfig};
use crate::storage::{
    ChannelCoefficientRecord, ModelSources, NoiseChannelView, NoiseTermView, SensorSetView,
    StorageError, Store, StoredSetId,
};

/// Standard gravity, m/s² (the g of µg; CGPM 1901).
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;
const DEG_PER_RAD: f64 = 180.0 / PI;
const SQRT_S_PER_SQRT_H: f64 = 60.0;
const S_PER_H: f64 = 3600.0;
const MICRO_G_PER_MPS2: f64 = 1e6 / STANDARD_GRAVITY_MPS2;

/// Gyro quantization: Q in rad → arcsec.
pub fn gyro_q_arcsec(q_rad: f64) -> f64 {
    q_rad * DEG_PER_RAD * 3600.0
}

/// Angle random walk: N in rad/s/√Hz (= rad/√s) → °/√h, N·(180/π)·60.
///
/// ```
/// let n = strapcal::noise_units::arw_deg_sqrt_h(1e-6);
/// assert!((n - 1e-6 * 180.0 / std::f64::consts::PI * 60.0).abs() < 1e-18);
/// ```
pub fn arw_deg_sqrt_h(n_rad_s_sqrt_hz: f64) -> f64 {
    n_rad_s_sqrt_hz * DEG_PER_RAD * SQRT_S_PER_SQRT_H
}

/// Gyro bias instability: B in rad/s → °/h.
pub fn gyro_b_deg_h(b_rad_s: f64) -> f64 {
    b_rad_s * DEG_PER_RAD * S_PER_H
}

/// Gyro rate random walk: K in rad/s/√s → °/h/√h.
pub fn gyro_k_deg_h_sqrt_h(k_rad_s_sqrt_s: f64) -> f64 {
    k_rad_s_sqrt_s * DEG_PER_RAD * S_PER_H * SQRT_S_PER_SQRT_H
}

/// Gyro rate ramp: R in rad/s² → °/h².
pub fn gyro_r_deg_h2(r_rad_s2: f64) -> f64 {
    r_rad_s2 * DEG_PER_RAD * S_PER_H * S_PER_H
}

/// Accelerometer quantization: Q in m/s²·s = m/s (velocity), unchanged.
pub fn accel_q_m_s(q_m_s: f64) -> f64 {
    q_m_s
}

/// Velocity random walk: N in m/s²/√Hz (= m/s/√s) → m/s/√h, N·60.
pub fn vrw_m_s_sqrt_h(n_mps2_sqrt_hz: f64) -> f64 {
    n_mps2_sqrt_hz * SQRT_S_PER_SQRT_H
}

/// Accelerometer bias instability: B in m/s² → µg (g = 9.80665 m/s²).
pub fn accel_b_ug(b_mps2: f64) -> f64 {
    b_mps2 * MICRO_G_PER_MPS2
}

/// Accelerometer rate random walk: K in m/s²/√s → µg/√h.
pub fn accel_k_ug_sqrt_h(k_mps2_sqrt_s: f64) -> f64 {
    k_mps2_sqrt_s * MICRO_G_PER_MPS2 * SQRT_S_PER_SQRT_H
}

/// Accelerometer rate ramp: R in m/s³ → µg/h.
pub fn accel_r_ug_h(r_mps3: f64) -> f64 {
    r_mps3 * MICRO_G_PER_MPS2 * S_PER_H
}

/// Which triad a channel belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// An accelerometer channel: SI unit m/s².
    Accelerometer,
    /// A gyro channel: SI unit rad/s.
    Gyro,
}

impl SensorKind {
    /// The stored kind of its sensor set: `"accelerometer"` or `"gyro"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Accelerometer => "accelerometer",
            Self::Gyro => "gyro",
        }
    }

    /// The SI unit of its reading.
    pub fn si_unit(self) -> &'static str {
        match self {
            Self::Accelerometer => "m/s²",
            Self::Gyro => "rad/s",
        }
    }
}

/// For term `symbol` (Q, N, B, K, R) of a channel of `kind`: the volts unit
/// `procedures::allan` gives it, the display unit and the factor from the SI unit to it.
pub fn term_unit(kind: SensorKind, symbol: &str) -> Option<(&'static str, &'static str, f64)> {
    use SensorKind::{Accelerometer as A, Gyro as G};
    Some(match (kind, symbol) {
        (G, "Q") => ("V·s", "arcsec", gyro_q_arcsec(1.0)),
        (G, "N") => ("V/√Hz", "°/√h", arw_deg_sqrt_h(1.0)),
        (G, "B") => ("V", "°/h", gyro_b_deg_h(1.0)),
        (G, "K") => ("V/√s", "°/h/√h", gyro_k_deg_h_sqrt_h(1.0)),
        (G, "R") => ("V/s", "°/h²", gyro_r_deg_h2(1.0)),
        (A, "Q") => ("V·s", "m/s", accel_q_m_s(1.0)),
        (A, "N") => ("V/√Hz", "m/s/√h", vrw_m_s_sqrt_h(1.0)),
        (A, "B") => ("V", "µg", accel_b_ug(1.0)),
        (A, "K") => ("V/√s", "µg/√h", accel_k_ug_sqrt_h(1.0)),
        (A, "R") => ("V/s", "µg/h", accel_r_ug_h(1.0)),
        _ => return None,
    })
}

/// A channel's sensitivity in volts per SI unit and the sets it comes from (traceability).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorScale {
    /// The triad.
    pub kind: SensorKind,
    /// Block axis of the channel, `"x"`, `"y"` or `"z"`.
    pub axis: String,
    /// The device's current sensor set of `kind` used (id in `sensor_sets`).
    pub sensor_set_id: i64,
    /// The run that fitted it (its `[sensors]` configuration gives c and the axis).
    pub sensor_run_id: i64,
    /// The channel set that fit was made against (`null`: none, gain 1).
    pub channel_set_id: Option<i64>,
    /// The run of that channel set.
    pub channel_run_id: Option<i64>,
    /// True if the device's current channel set is no longer `channel_set_id` (the sensor
    /// set should be recalibrated; the scale still uses the gain of `channel_set_id`).
    pub stale: bool,
    /// g_i of that channel set, dimensionless.
    pub gain: f64,
    /// S_ii (accelerometers) or M_ii (gyros) of the sensor set, dimensionless.
    pub scale_factor: f64,
    /// u(S_ii).
    pub scale_factor_u: f64,
    /// 1/c, the nominal sensitivity, volts per `si_unit`.
    pub nominal_v_per_si_unit: f64,
    /// s_i = g_i·S_ii/c, volts per `si_unit`.
    pub v_per_si_unit: f64,
    /// u(s_i) (from u(S_ii) alone, see the module docs), volts per `si_unit`.
    pub v_per_si_unit_u: f64,
    /// `"m/s²"` or `"rad/s"`.
    pub si_unit: String,
}

impl SensorScale {
    /// `terms` (volts units) in sensor display units, in the same order; an error names a
    /// term whose unit is not the volts unit expected.
    pub fn convert(&self, terms: &[NoiseTermView]) -> Result<Vec<NoiseTermView>, String> {
        let u_rel_scale = self.v_per_si_unit_u / self.v_per_si_unit;
        terms
            .iter()
            .map(|t| {
                let (volts_unit, unit, factor) = term_unit(self.kind, &t.term)
                    .ok_or_else(|| format!("unknown noise term {:?}", t.term))?;
                if t.unit != volts_unit {
                    return Err(format!(
                        "term {} is in {:?}, not the {volts_unit} expected",
                        t.term, t.unit
                    ));
                }
                let k = factor / self.v_per_si_unit;
                let value = t.value * k;
                Ok(NoiseTermView {
                    term: t.term.clone(),
                    value,
                    u: (t.u * k).hypot(value * u_rel_scale),
                    unit: unit.to_owned(),
                    significant: t.significant,
                })
            })
            .collect()
    }
}

/// One channel of `GET /api/runs/{id}/noise`: the stored view (volts) and its terms in sensor
/// units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseChannelUnits {
    /// The channel as stored, terms in volts units.
    #[serde(flatten)]
    pub channel: NoiseChannelView,
    /// The terms in sensor units (same order and significance as `terms`); `null` when
    /// `sensor_units_reason` says why not.
    pub sensor_terms: Option<Vec<NoiseTermView>>,
    /// The sensitivity they were divided by and its sets; `null` with the terms.
    pub sensor_scale: Option<SensorScale>,
    /// Why there are no sensor-unit terms (`null` when there are).
    pub sensor_units_reason: Option<String>,
}

/// One triad's current sensor set, ready to convert.
struct Triad {
    kind: SensorKind,
    set_id: i64,
    run_id: i64,
    diagonal: [f64; 3],
    diagonal_u: [f64; 3],
    channel_set_id: Option<i64>,
    channel_run_id: Option<i64>,
    stale: bool,
    /// The channel set the fit used (`None`: none, gain 1).
    channels: Option<Vec<ChannelCoefficientRecord>>,
    sensors: SensorsConfig,
}

impl Triad {
    fn names(&self) -> &[String; 3] {
        match self.kind {
            SensorKind::Accelerometer => &self.sensors.accel_channels,
            SensorKind::Gyro => &self.sensors.gyro_channels,
        }
    }

    /// SI unit per nominal volt, c.
    fn nominal_si_per_v(&self) -> f64 {
        let s = &self.sensors;
        match self.kind {
            SensorKind::Accelerometer => s.g_unit_mps2 / s.accel_v_per_g,
            SensorKind::Gyro => 1f64.to_radians() / s.gyro_v_per_deg_s,
        }
    }

    fn scale(&self, channel: &str) -> Option<Result<SensorScale, String>> {
        let k = self.names().iter().position(|n| n == channel)?;
        let gain = match &self.channels {
            None => 1.0,
            Some(set) => match set.iter().find(|c| c.name == channel) {
                Some(c) => c.gain,
                None => {
                    return Some(Err(format!(
                        "channel set {} has no channel {channel}",
                        self.channel_set_id.unwrap_or_default()
                    )));
                }
            },
        };
        let nominal = 1.0 / self.nominal_si_per_v();
        let s = gain * self.diagonal[k] * nominal;
        Some(Ok(SensorScale {
            kind: self.kind,
            axis: ["x", "y", "z"][k].into(),
            sensor_set_id: self.set_id,
            sensor_run_id: self.run_id,
            channel_set_id: self.channel_set_id,
            channel_run_id: self.channel_run_id,
            stale: self.stale,
            gain,
            scale_factor: self.diagonal[k],
            scale_factor_u: self.diagonal_u[k],
            nominal_v_per_si_unit: nominal,
            v_per_si_unit: s,
            v_per_si_unit_u: (s * self.diagonal_u[k] / self.diagonal[k]).abs(),
            si_unit: self.kind.si_unit().into(),
        }))
    }
}

/// What [`set_diagonal`] reads: the set's id, the diagonal, its u, and (channel set, channel
/// run, stale).
type SetDiagonal<'a> = (
    &'a StoredSetId,
    [f64; 3],
    [f64; 3],
    (Option<i64>, Option<i64>, bool),
);

/// A current sensor set's id, the diagonal of its scale/misalignment matrix and that
/// diagonal's u, and (channel set, channel run, stale) of the fit; `None` without a set.
/// `matrices` picks (S or M, its u) from the triad's estimate.
fn set_diagonal<'a, E>(
    id: &'a Option<StoredSetId>,
    view: &'a Option<SensorSetView<E>>,
    matrices: impl Fn(&E) -> (&[[f64; 3]; 3], &[[f64; 3]; 3]),
) -> Option<SetDiagonal<'a>> {
    let (Some(id), Some(v)) = (id, view) else {
        return None;
    };
    let d = |m: &[[f64; 3]; 3]| [m[0][0], m[1][1], m[2][2]];
    let (value, u) = matrices(&v.estimate);
    Some((
        id,
        d(value),
        d(u),
        (v.channel_set_id, v.channel_run_id, v.stale),
    ))
}

/// The current `kind` set of the device in `sources` with the configuration of its run and
/// the channel set it was fitted against; `Ok(None)` if there is none, `Ok(Some(Err))` with
/// the reason it cannot be used.
async fn triad(
    store: &Store,
    sources: &ModelSources,
    kind: SensorKind,
) -> Result<Option<Result<Triad, String>>, StorageError> {
    let c = &sources.coefficients;
    let read = match kind {
        SensorKind::Accelerometer => {
            set_diagonal(&sources.accelerometer_set, &c.accelerometer, |e| {
                (&e.scale_misalignment, &e.scale_misalignment_u)
            })
        }
        SensorKind::Gyro => set_diagonal(&sources.gyro_set, &c.gyro, |e| {
            (&e.scale_misalignment, &e.scale_misalignment_u)
        }),
    };
    let Some((id, diagonal, diagonal_u, fit)) = read else {
        return Ok(None);
    };
    let (channel_set_id, channel_run_id, stale) = fit;
    let name = kind.as_str();
    let Some(run) = store.run_detail(id.run_id).await? else {
        return Ok(Some(Err(format!(
            "the run {} of {name} set {} is not stored",
            id.run_id, id.set_id
        ))));
    };
    let sensors = match Config::parse(&run.config_toml) {
        Ok(config) => config.station.sensors,
        Err(e) => {
            return Ok(Some(Err(format!(
                "the configuration of run {} ({name} set {}) does not parse: {e:#}",
                id.run_id, id.set_id
            ))));
        }
    };
    let current_channel_set = sources.channel_set.as_ref().map(|s| s.set_id);
    let channels = match (channel_set_id, channel_run_id) {
        (None, _) => None,
        (Some(set), _) if Some(set) == current_channel_set => Some(c.channels.clone()),
        (Some(set), Some(channel_run)) => {
            match store
                .run_detail(channel_run)
                .await?
                .and_then(|d| d.coefficients)
            {
                Some(view) => Some(view.channels),
                None => {
                    return Ok(Some(Err(format!(
                        "channel set {set} (run {channel_run}) of {name} set {} is not readable",
                        id.set_id
                    ))));
                }
            }
        }
        (Some(set), None) => {
            return Ok(Some(Err(format!(
                "channel set {set} of {name} set {} has no run",
                id.set_id
            ))));
        }
    };
    Ok(Some(Ok(Triad {
        kind,
        set_id: id.set_id,
        run_id: id.run_id,
        diagonal,
        diagonal_u,
        channel_set_id,
        channel_run_id,
        stale,
        channels,
        sensors,
    })))
}

/// Every channel's sensitivity for `serial`'s current sets, or the reason there is none, in
/// the order of `channels` (channel names).
pub async fn sensor_scales(
    store: &Store,
    serial: &SerialNumber,
    channels: &[&str],
) -> Result<Vec<Result<SensorScale, String>>, StorageError> {
    let none = |why: String| channels.iter().map(|_| Err(why.clone())).collect();
    let Some(sources) = store.model_sources(serial).await? else {
        return Ok(none(format!(
            "{serial} has no calibration set: run `--procedure full` (or accel, gyro) first"
        )));
    };
    let mut triads = Vec::new();
    let mut missing = Vec::new();
    for kind in [SensorKind::Accelerometer, SensorKind::Gyro] {
        match triad(store, &sources, kind).await? {
            Some(Ok(t)) => triads.push(t),
            Some(Err(why)) => missing.push((kind, why)),
            None => missing.push((
                kind,
                format!(
                    "{serial} has no current {} set: run `--procedure full` (or {}) first",
                    kind.as_str(),
                    match kind {
                        SensorKind::Accelerometer => "accel",
                        SensorKind::Gyro => "gyro",
                    }
                ),
            )),
        }
    }
    Ok(channels
        .iter()
        .map(|&name| {
            if let Some(scale) = triads.iter().find_map(|t| t.scale(name)) {
                return scale;
            }
            if triads.is_empty() {
                let whys: Vec<&str> = missing.iter().map(|(_, why)| why.as_str()).collect();
                return Err(whys.join("; "));
            }
            // A channel of a triad without a usable set, as the other triad's run names it.
            for (kind, why) in &missing {
                let named = triads.iter().any(|t| match kind {
                    SensorKind::Accelerometer => t.sensors.accel_channels.iter().any(|n| n == name),
                    SensorKind::Gyro => t.sensors.gyro_channels.iter().any(|n| n == name),
                });
                if named {
                    return Err(why.clone());
                }
            }
            Err(format!(
                "{name} is not an accelerometer or gyro channel of the sensor sets' runs"
            ))
        })
        .collect())
}

/// The channels of a noise run of `serial` with their terms in sensor units.
pub async fn with_sensor_units(
    store: &Store,
    serial: &SerialNumber,
    channels: Vec<NoiseChannelView>,
) -> Result<Vec<NoiseChannelUnits>, StorageError> {
    let names: Vec<&str> = channels.iter().map(|c| c.channel.as_str()).collect();
    let scales = sensor_scales(store, serial, &names).await?;
    Ok(channels
        .into_iter()
        .zip(scales)
        .map(|(channel, scale)| {
            let converted = scale.and_then(|s| Ok((s.convert(&channel.terms)?, s)));
            match converted {
                Ok((terms, scale)) => NoiseChannelUnits {
                    channel,
                    sensor_terms: Some(terms),
                    sensor_scale: Some(scale),
                    sensor_units_reason: None,
                },
                Err(why) => NoiseChannelUnits {
                    channel,
                    sensor_terms: None,
                    sensor_scale: None,
                    sensor_units_reason: Some(why),
                },
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gyro_scale(v_per_rad_s: f64, u_rel: f64) -> SensorScale {
        SensorScale {
            kind: SensorKind::Gyro,
            axis: "x".into(),
            sensor_set_id: 1,
            sensor_run_id: 1,
            channel_set_id: None,
            channel_run_id: None,
            stale: false,
            gain: 1.0,
            scale_factor: 1.0,
            scale_factor_u: u_rel,
            nominal_v_per_si_unit: v_per_rad_s,
            v_per_si_unit: v_per_rad_s,
            v_per_si_unit_u: v_per_rad_s * u_rel,
            si_unit: "rad/s".into(),
        }
    }

    fn term(symbol: &str, value: f64, u: f64, unit: &str) -> NoiseTermView {
        NoiseTermView {
            term: symbol.into(),
            value,
            u,
            unit: unit.into(),
            significant: true,
        }
    }

    #[test]
    fn datasheet_figures_convert_as_published() {
        // 1 °/√h = (π/180)/60 rad/√s; 1 °/h = (π/180)/3600 rad/s; 1 µg = 9.80665e-6 m/s².
        let rad = PI / 180.0;
        assert!((arw_deg_sqrt_h(rad / 60.0) - 1.0).abs() < 1e-12);
        assert!((gyro_b_deg_h(rad / 3600.0) - 1.0).abs() < 1e-12);
        assert!((gyro_k_deg_h_sqrt_h(rad / 3600.0 / 60.0) - 1.0).abs() < 1e-12);
        assert!((gyro_r_deg_h2(rad / 3600.0 / 3600.0) - 1.0).abs() < 1e-12);
        assert!((gyro_q_arcsec(rad / 3600.0) - 1.0).abs() < 1e-12);
        assert!((accel_b_ug(9.80665e-6) - 1.0).abs() < 1e-12);
        assert!((vrw_m_s_sqrt_h(1.0 / 60.0) - 1.0).abs() < 1e-12);
        assert!((accel_k_ug_sqrt_h(9.80665e-6 / 60.0) - 1.0).abs() < 1e-12);
        assert!((accel_r_ug_h(9.80665e-6 / 3600.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn terms_divide_by_the_scale_and_add_its_u_in_quadrature() {
        // DNG-15 nominal: 10 V per 60 °/s.
        let s = 10.0 / 60.0 * 180.0 / PI;
        let out = gyro_scale(s, 0.01)
            .convert(&[term("N", 1e-6, 1e-8, "V/√Hz"), term("B", 2e-6, 0.0, "V")])
            .unwrap();
        let n = 1e-6 / s * 180.0 / PI * 60.0;
        assert_eq!(out[0].unit, "°/√h");
        assert!((out[0].value / n - 1.0).abs() < 1e-12);
        assert!((out[0].u / (n * 0.01f64.hypot(0.01)) - 1.0).abs() < 1e-12);
        assert_eq!(out[1].unit, "°/h");
        assert!((out[1].u / (out[1].value * 0.01) - 1.0).abs() < 1e-12);
        let wrong = gyro_scale(s, 0.0).convert(&[term("N", 1.0, 0.1, "counts/√Hz")]);
        assert!(wrong.unwrap_err().contains("counts/√Hz"));
    }
}
