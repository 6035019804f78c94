//! The certificate's texts: the method, the conditions, the references, the decision rule
//! and the verification checks, from the run's stored configuration and measurements; and
//! how a value and its expanded uncertainty are rounded for print.

use super::{COVERAGE_K, CheckRow, Line, ReferenceRow};
use crate::storage::RunDetail;

/// The method of `procedure`, with its reference.
pub(super) fn method_text(procedure: &str) -> String {
    const CHANNELS: &str = "two-stage channel calibration: zero and full-scale stages against \
        the reference voltage, all channels at once, averaged over cycles and stages, the \
        number of cycles computed from the measured noise, then verified on a fresh zero and \
        reference measurement (strapcal method notes §3)";
    const ACCEL: &str = "accelerometer triad calibration from static positions with local \
        gravity as the reference: scale factors, misalignment and bias by least squares \
        (12 parameters, 15 with pendulosity), verified at positions kept out of the fit \
        (strapcal method notes §2, §3)";
    const GYRO: &str = "gyro triad calibration from static positions (Earth rate) and rate-table \
        rotations: bias, scale, misalignment and g-sensitivity by least squares, verified at \
        positions and rates kept out of the fit (strapcal method notes §2, §3)";
    match procedure {
        "channels" => format!("Procedure channels: {CHANNELS}."),
        "accel" => format!("Procedure accel: {ACCEL}."),
        "gyro" => format!("Procedure gyro: {GYRO}."),
        "full" => format!("Procedure full: {CHANNELS}; then {ACCEL}; then {GYRO}."),
        other => format!("Procedure {other} (strapcal method notes)."),
    }
}

/// What the certificate needs from the run's stored configuration (TOML); absent keys stay
/// `None` and are said to be not recorded.
#[derive(Debug, Default)]
pub(super) struct RunConfig {
    pub(super) model: Option<String>,
    zero_limit_v: Option<f64>,
    reference_limit_v: Option<f64>,
    coverage_k: Option<f64>,
    latitude_deg: Option<f64>,
    height_m: Option<f64>,
    gravity_mps2: Option<f64>,
    table_rate_u_ppm: Option<f64>,
}

impl RunConfig {
    pub(super) fn parse(text: &str) -> Self {
        let Ok(table) = text.parse::<toml::Table>() else {
            return Self::default();
        };
        let get = |section: &str, key: &str| table.get(section).and_then(|s| s.get(key));
        let num = |section: &str, key: &str| {
            get(section, key).and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
        };
        Self {
            model: get("sensors", "limits")
                .and_then(|l| l.get("model"))
                .and_then(|m| m.as_str())
                .map(str::to_owned),
            zero_limit_v: num("verification", "zero_limit_v"),
            reference_limit_v: num("verification", "reference_limit_v"),
            coverage_k: num("verification", "coverage_k"),
            latitude_deg: num("sensors", "latitude_deg"),
            height_m: num("sensors", "height_m"),
            gravity_mps2: num("sensors", "gravity_mps2"),
            table_rate_u_ppm: num("sensors", "table_rate_u_ppm"),
        }
    }
}

pub(super) fn conditions(config: &RunConfig, detail: &RunDetail) -> Vec<Line> {
    let mut lines = vec![Line {
        label: "ambient temperature".into(),
        text: "not recorded (the station records no temperature)".into(),
    }];
    if detail.accelerometer.is_some() || detail.gyro.is_some() {
        let site = match (config.latitude_deg, config.height_m) {
            (Some(lat), Some(h)) => format!("latitude {lat}°, height {h} m"),
            _ => "not recorded in the run's configuration".into(),
        };
        lines.push(Line {
            label: "site".into(),
            text: site,
        });
    }
    lines
}

pub(super) fn references(detail: &RunDetail, config: &RunConfig) -> Vec<ReferenceRow> {
    let run = &detail.run;
    let mut rows = vec![ReferenceRow {
        quantity: "reference voltage U_ref (channel gains)".into(),
        instrument: run.reference_instrument.clone(),
        certificate: run.reference_certificate.clone(),
        value: format!("{} V", run.reference_value_v),
        u: format!("{} V", run.reference_u_v),
    }];
    if let Some(set) = &detail.accelerometer {
        let source = if config.gravity_mps2.is_some() {
            "measured local gravity, from the station configuration"
        } else {
            "WGS-84 normal gravity at the site (computed)"
        };
        rows.push(ReferenceRow {
            quantity: "local gravity g (accelerometers)".into(),
            instrument: source.into(),
            certificate: "none recorded".into(),
            value: format!("{} m/s²", set.estimate.gravity_mps2),
            u: "not recorded".into(),
        });
    }
    if let Some(set) = &detail.gyro {
        rows.push(ReferenceRow {
            quantity: "Earth rate at the site; table rate (gyros)".into(),
            instrument: format!(
                "WGS-84 Earth rate at latitude {}°; rate table",
                set.estimate.latitude_deg
            ),
            certificate: "none recorded".into(),
            value: "rates of the run's configuration".into(),
            u: match config.table_rate_u_ppm {
                Some(ppm) => format!("table rate {ppm} ppm"),
                None => "not recorded".into(),
            },
        });
    }
    rows
}

pub(super) fn decision_rule(config: &RunConfig) -> String {
    let k = config
        .coverage_k
        .map(|k| k.to_string())
        .unwrap_or_else(|| "k (not recorded)".into());
    let limits = match (config.zero_limit_v, config.reference_limit_v) {
        (Some(z), Some(r)) => format!(
            " Channel verification limits of this run: corrected zero within ±{z} V, corrected \
             reference within U_ref ±{r} V; sensor parameters and residuals against the block \
             model's datasheet limits, listed with each check."
        ),
        _ => " The limits are listed with each check.".into(),
    };
    format!(
        "Each verification result is judged with a guard band equal to its expanded uncertainty \
         U = k·u, k = {k} (ILAC-G8:09/2019, guard band w = U): pass when value ± U lies within \
         the limits, fail when value ± U lies entirely outside them, marginal when it straddles \
         a limit. The run fails, and gets no certificate, when any result is fail; marginal \
         results do not fail the run and are reported below as marginal.{limits}"
    )
}

pub(super) fn checks(detail: &RunDetail) -> Vec<CheckRow> {
    detail
        .measurements
        .iter()
        .filter(|m| m.lower_limit.is_some() || m.upper_limit.is_some())
        .map(|m| {
            let (value, u) = format_with_u(m.value, COVERAGE_K * m.u);
            let bound = |b: Option<f64>| b.map(|b| format!("{b:e}")).unwrap_or_else(|| "-".into());
            let channel = m
                .channel
                .as_deref()
                .map(|c| format!(" {c}"))
                .unwrap_or_default();
            CheckRow {
                quantity: format!("{}: {}{channel}", m.step, m.name),
                value,
                expanded_u: u,
                limits: format!("[{}, {}]", bound(m.lower_limit), bound(m.upper_limit)),
                unit: m.unit.clone(),
                verdict: m.verdict.clone().unwrap_or_else(|| "-".into()),
            }
        })
        .collect()
}

/// `value` and its expanded uncertainty `u` as printed: U with two significant digits,
/// the value to the same decimal place; in fixed notation down to 10⁻⁹, else both scaled by
/// the same power of ten (`123.4e-12`).
pub fn format_with_u(value: f64, u: f64) -> (String, String) {
    if !(u.is_finite() && u > 0.0) {
        return (format!("{value}"), format!("{u}"));
    }
    let decimals = 1 - u.log10().floor() as i32;
    // Rounding may carry U to the next decade (9.96 → 10): one digit fewer then.
    let decimals = if round_to(u, decimals) >= 10f64.powi(2 - decimals) {
        decimals - 1
    } else {
        decimals
    };
    if (0..=9).contains(&decimals) {
        let d = decimals as usize;
        (format!("{value:.d$}"), format!("{u:.d$}"))
    } else if decimals < 0 {
        (
            format!("{:.0}", round_to(value, decimals)),
            format!("{:.0}", round_to(u, decimals)),
        )
    } else {
        let exponent = -decimals + 1;
        let scale = 10f64.powi(exponent);
        (
            format!("{:.1}e{exponent}", value / scale),
            format!("{:.1}e{exponent}", u / scale),
        )
    }
}

fn round_to(x: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (x * scale).round() / scale
}
