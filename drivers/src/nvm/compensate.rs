//! What a board computes from one frame of raw codes with its active model: calibrated
//! specific force, angular rate and temperatures (`docs/nvm.md` §5, step by step).
//!
//! 1. nominal volts vᵢ = codeᵢ · adc_full_scale_v / 2^(adc_bits − 1);
//! 2. temperatures T_r = Σⱼ aⱼ·(v_ch(r) − v0)ʲ for each described sensor r;
//! 3. each thermal group at its sensor's T, clamped to [min − margin, max + margin]:
//!    p(T) = Σⱼ cⱼ·(T − T0)ʲ replaces its target parameter;
//! 4. corrected volts uᵢ = (vᵢ − offsetᵢ) / gainᵢ;
//! 5. per axis k, the nominal reading r_k = u_ch(k) · units_per_v_k;
//! 6. accelerometers a₀ = S⁻¹·(f − b); with pendulosity a = S⁻¹·(f − b − q),
//!    qᵢ = χᵢ·a₀ᵢ·a₀_⊥(i) (one fixed-point step; without it a = a₀);
//! 7. gyros ω = M⁻¹·(w − b − G·a), a from step 6 (the raw f without an accelerometer model).
//!
//! S⁻¹ and M⁻¹ are the adjugate over the determinant (`docs/nvm.md` §5.3), so a firmware and
//! the Python check (`tests/interop/nvm_check.py`) compute the same numbers to rounding.

use super::image::{BlockModel, TemperatureRole, ThermalTarget};

/// Status bits of a compensated frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CompensationStatus(pub u8);

impl CompensationStatus {
    /// A code of an axis or temperature channel is at the ADC's limit.
    pub const SATURATED: u8 = 0x01;
    /// A thermal group's temperature was outside its range ± margin and was clamped.
    pub const OUTSIDE_THERMAL_RANGE: u8 = 0x02;
    /// The model has no thermal group: the constant sets were applied.
    pub const NO_THERMAL_MODEL: u8 = 0x04;
    /// No accelerometer model: the specific force is the nominal reading.
    pub const NO_ACCEL_MODEL: u8 = 0x08;
    /// No gyro model: the rate is the nominal reading.
    pub const NO_GYRO_MODEL: u8 = 0x10;

    /// Whether `bit` is set.
    pub fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

/// One compensated frame, in the block frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compensated {
    /// Specific force x, y, z, m/s².
    pub accel_mps2: [f64; 3],
    /// Angular rate x, y, z, rad/s.
    pub rate_rad_s: [f64; 3],
    /// The accelerometers' and the gyros' temperature sensor, °C (NaN where the model has no
    /// transfer for it).
    pub temperature_c: [f64; 2],
    /// What was and was not applied.
    pub status: CompensationStatus,
}

/// A decoded model ready to compensate frames of a board with a given ADC.
#[derive(Debug, Clone)]
pub struct Compensator {
    model: BlockModel,
    volts_per_code: f64,
    code_max: i32,
}

impl Compensator {
    /// For a board of `adc_bits` bits and `adc_full_scale_v` (its IDENTITY); fails for an
    /// ADC outside 2–32 bits or a model whose S or M is singular.
    pub fn new(model: BlockModel, adc_bits: u8, adc_full_scale_v: f64) -> Result<Self, String> {
        let adc_ok =
            (2..=32).contains(&adc_bits) && adc_full_scale_v.is_finite() && adc_full_scale_v > 0.0;
        if !adc_ok {
            return Err(format!(
                "ADC of {adc_bits} bits, full scale {adc_full_scale_v} V: not a board's"
            ));
        }
        if let Some(a) = &model.accelerometers
            && inverse(&a.scale_misalignment).is_none()
        {
            return Err("the accelerometers' S is singular".into());
        }
        if let Some(g) = &model.gyros
            && inverse(&g.scale_misalignment).is_none()
        {
            return Err("the gyros' M is singular".into());
        }
        let half = 2f64.powi(i32::from(adc_bits) - 1);
        Ok(Self {
            model,
            volts_per_code: adc_full_scale_v / half,
            code_max: (half - 1.0) as i32,
        })
    }

    /// The model.
    pub fn model(&self) -> &BlockModel {
        &self.model
    }

    /// Compensates one frame; `codes[i]` is channel i's raw code (every channel of the
    /// board, as acquired at one instant).
    pub fn compensate(&self, codes: &[i32]) -> Compensated {
        let m = &self.model;
        let n = m.channels.len();
        let mut status = 0u8;
        let code = |ch: u8| codes.get(usize::from(ch)).copied().unwrap_or(0);
        let saturated = |ch: u8| {
            let c = code(ch);
            c >= self.code_max || c < -self.code_max
        };
        // 1. Nominal volts.
        let v = |ch: u8| f64::from(code(ch)) * self.volts_per_code;
        // 2. Temperatures.
        let mut temperature_c = [f64::NAN; 2];
        for t in &m.temperature_sensors {
            if saturated(t.channel) {
                status |= CompensationStatus::SATURATED;
            }
            temperature_c[t.role as usize] = horner(&t.coefficients, v(t.channel) - t.v0_v);
        }
        // 3. Parameters: the constant sets, then what the thermal groups replace.
        let mut offsets: Vec<f64> = m.channels.iter().map(|c| c.offset_v).collect();
        let mut gains: Vec<f64> = m.channels.iter().map(|c| c.gain).collect();
        let mut accel = m.accelerometers.as_ref().map(|a| {
            let mut p = [0.0; 12];
            p[..9].copy_from_slice(a.scale_misalignment.as_flattened());
            p[9..].copy_from_slice(&a.bias_mps2);
            p
        });
        let mut gyro = m.gyros.as_ref().map(|g| {
            let mut p = [0.0; 21];
            p[..9].copy_from_slice(g.scale_misalignment.as_flattened());
            p[9..12].copy_from_slice(&g.bias_rad_s);
            p[12..].copy_from_slice(g.g_sensitivity_rad_s_per_mps2.as_flattened());
            p
        });
        if m.thermal.is_empty() {
            status |= CompensationStatus::NO_THERMAL_MODEL;
        }
        for group in &m.thermal {
            let t = temperature_c[group.index as usize];
            let (lo, hi) = (
                group.range_c[0] - group.margin_c,
                group.range_c[1] + group.margin_c,
            );
            let t = if t < lo || t > hi || t.is_nan() {
                status |= CompensationStatus::OUTSIDE_THERMAL_RANGE;
                if t.is_nan() {
                    group.t0_c
                } else {
                    t.clamp(lo, hi)
                }
            } else {
                t
            };
            for p in &group.polynomials {
                let value = horner(&p.coefficients, t - group.t0_c);
                let k = usize::from(p.target);
                match group.target {
                    ThermalTarget::Accelerometers => {
                        if let Some(a) = &mut accel {
                            a[k] = value;
                        }
                    }
                    ThermalTarget::Gyros => {
                        if let Some(g) = &mut gyro {
                            g[k] = value;
                        }
                    }
                    ThermalTarget::Channels if k / 2 < n => {
                        if k % 2 == 0 {
                            offsets[k / 2] = value;
                        } else {
                            gains[k / 2] = value;
                        }
                    }
                    ThermalTarget::Channels => {}
                }
            }
        }
        // 4–5. Corrected volts, nominal readings.
        let mut reading = [0.0; 6];
        for (k, r) in reading.iter_mut().enumerate() {
            let ch = m.axes.channel[k];
            if saturated(ch) {
                status |= CompensationStatus::SATURATED;
            }
            let i = usize::from(ch).min(n.saturating_sub(1));
            let u = (v(ch) - offsets.get(i).copied().unwrap_or(0.0))
                / gains.get(i).copied().unwrap_or(1.0);
            *r = u * m.axes.units_per_v[k];
        }
        let f = [reading[0], reading[1], reading[2]];
        let w = [reading[3], reading[4], reading[5]];
        // 6. Accelerometers.
        let a = match &accel {
            Some(p) => {
                let s_inv = inverse(&matrix(&p[..9])).unwrap_or([[f64::NAN; 3]; 3]);
                let e = sub(f, [p[9], p[10], p[11]]);
                let a0 = mul(&s_inv, e);
                match m.accelerometers.as_ref().and_then(|s| s.pendulosity) {
                    Some(pend) => {
                        let q: [f64; 3] = std::array::from_fn(|i| {
                            pend.chi_s2_per_m[i]
                                * a0[i]
                                * a0[usize::from(pend.perpendicular_axis[i])]
                        });
                        mul(&s_inv, sub(e, q))
                    }
                    None => a0,
                }
            }
            None => {
                status |= CompensationStatus::NO_ACCEL_MODEL;
                f
            }
        };
        // 7. Gyros.
        let rate = match &gyro {
            Some(p) => {
                let m_inv = inverse(&matrix(&p[..9])).unwrap_or([[f64::NAN; 3]; 3]);
                let g_a = mul(&matrix(&p[12..21]), a);
                mul(&m_inv, sub(sub(w, [p[9], p[10], p[11]]), g_a))
            }
            None => {
                status |= CompensationStatus::NO_GYRO_MODEL;
                w
            }
        };
        Compensated {
            accel_mps2: a,
            rate_rad_s: rate,
            temperature_c,
            status: CompensationStatus(status),
        }
    }

    /// The channels a compensated frame depends on (axes and temperature sensors), as a
    /// channel mask.
    pub fn channel_mask(&self) -> u32 {
        let m = &self.model;
        m.axes
            .channel
            .iter()
            .copied()
            .chain(m.temperature_sensors.iter().map(|t| t.channel))
            .fold(0u32, |mask, ch| mask | (1u32 << (ch % 32)))
    }

    /// Whether the model describes the temperature sensor of `role`.
    pub fn has_temperature(&self, role: TemperatureRole) -> bool {
        self.model
            .temperature_sensors
            .iter()
            .any(|t| t.role == role)
    }
}

/// Σⱼ cⱼ·xʲ by Horner's rule (from the highest coefficient down).
fn horner(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, cj| acc * x + cj)
}

fn matrix(p: &[f64]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| p[3 * i + j]))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| a[i] - b[i])
}

fn mul(m: &[[f64; 3]; 3], x: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| m[i][0] * x[0] + m[i][1] * x[1] + m[i][2] * x[2])
}

/// The inverse of a 3×3 matrix as adjugate / determinant (`docs/nvm.md` §5.3): cofactor
/// C_ij = m[(i+1)%3][(j+1)%3]·m[(i+2)%3][(j+2)%3] − m[(i+1)%3][(j+2)%3]·m[(i+2)%3][(j+1)%3],
/// det = Σⱼ m[0][j]·C_0j, inverse[i][j] = C_ji / det. `None` when det is 0 or not finite.
pub fn inverse(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        m[(i + 1) % 3][(j + 1) % 3] * m[(i + 2) % 3][(j + 2) % 3]
            - m[(i + 1) % 3][(j + 2) % 3] * m[(i + 2) % 3][(j + 1) % 3]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    Some(std::array::from_fn(|i| {
        std::array::from_fn(|j| c(j, i) / det)
    }))
}
