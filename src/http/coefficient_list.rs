//! Every coefficient of a calibration as one flat list, for the drift plots and the run
//! comparison: channel offsets and gains per channel, then the accelerometer and gyro
//! parameters in their stored order. Each has an id used in URLs (`offset.ax`, `gain.ax`,
//! `accelerometer.b_x`, `gyro.M_xy`), its stored SI value and standard uncertainty, and the
//! datasheet unit it is shown in (the same as the device page's tables: µV, ppm, mg, mrad,
//! %, °/h, (°/h)/g).

use serde::Serialize;

use super::sensors::{deg_per_h, deg_per_h_per_g, mg};
use crate::storage::{
    AccelerometerEstimateView, ChannelCoefficientRecord, DriftCoefficient, GyroEstimateView,
    SensorSetView,
};

/// One coefficient of one calibration, stored units.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Coefficient {
    /// URL id: `offset.ax`, `gain.ax`, `accelerometer.S_xy`, `gyro.b_z`.
    pub id: String,
    /// Value, stored unit (SI).
    pub value: f64,
    /// Standard uncertainty (k = 1), stored unit.
    pub u: f64,
}

/// How a coefficient is shown: `shown = (value − reference) × scale` in `unit`, and
/// `u_shown = u × scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(super) struct Display {
    /// What the shown value is, e.g. `gain − 1`, `bias`.
    pub quantity: &'static str,
    /// Subtracted before scaling (1 for a scale factor or gain, else 0).
    pub reference: f64,
    /// Stored unit → shown unit.
    pub scale: f64,
    /// Shown unit.
    pub unit: &'static str,
}

impl Display {
    /// `value` in the shown unit.
    pub fn value(&self, value: f64) -> f64 {
        (value - self.reference) * self.scale
    }

    /// A difference or an uncertainty in the shown unit.
    pub fn delta(&self, delta: f64) -> f64 {
        delta * self.scale
    }
}

/// The coefficient a URL id names and how it is shown; `None` for an id of no known form.
pub(super) fn parse_id(id: &str) -> Option<(DriftCoefficient, Display)> {
    let (group, name) = id.split_once('.')?;
    let valid_name = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'));
    if !valid_name {
        return None;
    }
    let display = display(group, name)?;
    let which = match group {
        "offset" | "gain" => DriftCoefficient::Channel {
            coefficient: group.to_owned(),
            channel: name.to_owned(),
        },
        _ => DriftCoefficient::Sensor {
            kind: group.to_owned(),
            name: name.to_owned(),
        },
    };
    Some((which, display))
}

/// How coefficient `name` of `group` is shown (`None`: not a coefficient strapcal stores).
pub(super) fn display(group: &str, name: &str) -> Option<Display> {
    let off_diagonal = |rest: &str| rest.len() == 2 && rest[..1] != rest[1..];
    let d = |quantity, reference, scale, unit| Display {
        quantity,
        reference,
        scale,
        unit,
    };
    Some(match (group, name.split_once('_')) {
        ("offset", _) => d("offset", 0.0, 1e6, "µV"),
        ("gain", _) => d("gain − 1", 1.0, 1e6, "ppm"),
        ("accelerometer", Some(("b", _))) => d("bias", 0.0, mg(1.0), "mg"),
        ("accelerometer", Some(("S", ij))) if off_diagonal(ij) => {
            d("misalignment", 0.0, 1e3, "mrad")
        }
        ("accelerometer", Some(("S", _))) => d("scale factor − 1", 1.0, 1e6, "ppm"),
        ("accelerometer", Some(("chi", _))) => d("pendulosity", 0.0, 1.0, "s²/m"),
        ("gyro", Some(("b", _))) => d("bias", 0.0, deg_per_h(1.0), "°/h"),
        ("gyro", Some(("M", ij))) if off_diagonal(ij) => d("misalignment", 0.0, 1e3, "mrad"),
        ("gyro", Some(("M", _))) => d("scale factor − 1", 1.0, 1e2, "%"),
        ("gyro", Some(("G", _))) => d("g-sensitivity", 0.0, deg_per_h_per_g(1.0), "(°/h)/g"),
        _ => return None,
    })
}

/// The coefficients of a channel set and the two sensor sets, in display order.
pub(super) fn coefficients(
    channels: &[ChannelCoefficientRecord],
    accelerometer: Option<&SensorSetView<AccelerometerEstimateView>>,
    gyro: Option<&SensorSetView<GyroEstimateView>>,
) -> Vec<Coefficient> {
    let mut list = Vec::new();
    for c in channels {
        list.push(Coefficient {
            id: format!("offset.{}", c.name),
            value: c.offset_v,
            u: c.offset_u_v,
        });
    }
    for c in channels {
        list.push(Coefficient {
            id: format!("gain.{}", c.name),
            value: c.gain,
            u: c.gain_u,
        });
    }
    let sensor = |kind: &str, parameters: &[crate::storage::ParameterView]| {
        parameters
            .iter()
            .map(|p| Coefficient {
                id: format!("{kind}.{}", p.name),
                value: p.value,
                u: p.u,
            })
            .collect::<Vec<_>>()
    };
    if let Some(a) = accelerometer {
        list.extend(sensor("accelerometer", &a.estimate.parameters));
    }
    if let Some(g) = gyro {
        list.extend(sensor("gyro", &g.estimate.parameters));
    }
    list
}

/// `value` with `significant` digits: plain decimals between 1e-3 and 1e6, else exponent
/// form.
pub(super) fn format_number(value: f64, significant: usize) -> String {
    if !value.is_finite() {
        return value.to_string();
    }
    let a = value.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{:.*e}", significant.saturating_sub(1), value);
    }
    let digits_before = if a < 1.0 {
        1
    } else {
        a.log10().floor() as usize + 1
    };
    let decimals = if a == 0.0 {
        significant.saturating_sub(1)
    } else if a < 1.0 {
        // Leading zeros after the point do not count.
        (significant as i32 - 1 - a.log10().floor() as i32).max(0) as usize
    } else {
        significant.saturating_sub(digits_before)
    };
    format!("{value:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_parse_into_what_they_name() {
        let (which, d) = parse_id("offset.ax").unwrap();
        assert_eq!(
            which,
            DriftCoefficient::Channel {
                coefficient: "offset".into(),
                channel: "ax".into()
            }
        );
        assert_eq!(d.unit, "µV");
        assert_eq!(parse_id("accelerometer.S_xy").unwrap().1.unit, "mrad");
        assert_eq!(parse_id("accelerometer.S_yy").unwrap().1.unit, "ppm");
        assert_eq!(parse_id("gyro.M_zz").unwrap().1.unit, "%");
        assert_eq!(parse_id("gyro.b_x").unwrap().1.unit, "°/h");
        assert!(parse_id("gyro.Q_x").is_none());
        assert!(parse_id("nonsense").is_none());
        assert!(parse_id("offset.a/b").is_none());
        assert!((parse_id("gain.ay").unwrap().1.value(1.000002) - 2.0).abs() < 1e-6);
    }

    #[test]
    fn numbers_keep_their_significant_digits() {
        assert_eq!(format_number(1.25e-4, 4), "1.250e-4");
        assert_eq!(format_number(0.012345, 3), "0.0123");
        assert_eq!(format_number(123.456, 4), "123.5");
        assert_eq!(format_number(0.0, 3), "0.00");
        assert_eq!(format_number(-2.5, 3), "-2.50");
    }
}
