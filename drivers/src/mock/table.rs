//! A rate table that really turns: the block's attitude integrated sample by sample, with the
//! table's imperfections (acceleration ramps, wobble, rate ripple, a deliberate bump).
//!
//! The block sits at the table's centre (no centripetal term) with the table axis along the
//! unit block axis e. The table angle θ(t) is integrated from its rate; the block's attitude
//! and what its sensors feel follow (frames as in [`super::motion`]):
//!
//! ```text
//!     θ̇(t)     = r(t)·(1 + ρ·sin(k·θ))             r ramps to the commanded rate at |ṙ| = α
//!     τ(t)     = ε·sin θ + β(t)                      tilt about p ⊥ e: wobble ε, bump β
//!     C_b←n(t) = R_p(−τ)·R_e(−θ)·C₀                  C₀ the attitude at θ = 0, τ = 0
//!     ω_b(t)   = τ̇·p + R_p(−τ)·(θ̇·e) + C_b←n(t)·Ω_n   Ω_n = (U·cos φ, 0, −U·sin φ)
//!     f_b(t)   = −g·C_b←n(t)·(0, 0, 1)
//! ```
//!
//! with R_a(x) the rotation by x about a (right hand), p the next block axis after e (X→Y,
//! Y→Z, Z→X; for a general e, the unit vector e × X or e × Y), and the bump a half-sine rate
//! pulse about p, β̇ = A·sin(π·(t − t_b)/D) for t_b ≤ t ≤ t_b + D, which leaves the block
//! tilted by 2AD/π. With the table axis vertical, the horizontal Earth rate turns in the block
//! frame at −θ̇: a sinusoid of amplitude U·cos φ on the two axes across the table axis
//! (≈ 10 °/h at 48°), which averages to zero over whole revolutions only.
//!
//! The integration is explicit per sample (θ advanced with the rate at the start of the
//! sample); at 1 kHz and 30 °/s a step is 0.03°, and the angle after N steps is exact for a
//! constant rate.

use nalgebra::{Rotation3, Unit, Vector3};

use super::motion::{MotionSite, MotionState};

/// The table's imperfections (all zero or off: a perfect table, except for the ramps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableImperfections {
    /// Acceleration and deceleration of the table rate, rad/s² (∞ = a step).
    pub accel_rad_s2: f64,
    /// Wobble: tilt amplitude ε of the table top about p, once per revolution, rad.
    pub wobble_rad: f64,
    /// Rate ripple ρ, as a fraction of the rate.
    pub ripple_fraction: f64,
    /// Rate ripple cycles per revolution k.
    pub ripple_per_rev: f64,
    /// A deliberate bump (the table knocked), if any.
    pub bump: Option<TableBump>,
}

impl Default for TableImperfections {
    /// A 100 °/s² ramp; no wobble, ripple or bump.
    fn default() -> Self {
        Self {
            accel_rad_s2: 100f64.to_radians(),
            wobble_rad: 0.0,
            ripple_fraction: 0.0,
            ripple_per_rev: 1.0,
            bump: None,
        }
    }
}

/// A half-sine rate pulse about p (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableBump {
    /// When it starts, s after the table reached its commanded rate.
    pub at_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// Its peak rate A, rad/s.
    pub peak_rate_rad_s: f64,
}

/// The table turning (or spinning up or down): what a rig publishes for the device to
/// integrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableMotion {
    /// C_b←n at θ = 0.
    pub c_start: Rotation3<f64>,
    /// The table axis e, block frame.
    pub axis_block: Unit<Vector3<f64>>,
    /// The commanded rate about e, rad/s (right hand; 0 = stopping).
    pub rate_rad_s: f64,
    /// The table rate when this motion starts, rad/s (0 from rest; the rate when stopping).
    pub start_rate_rad_s: f64,
    /// θ when this motion starts, rad.
    pub start_angle_rad: f64,
    /// Where the block is on the Earth.
    pub site: MotionSite,
    /// The table's imperfections.
    pub imperfections: TableImperfections,
}

impl TableMotion {
    /// The angle the ramp from `start_rate_rad_s` to the commanded rate sweeps, rad.
    pub fn ramp_angle_rad(&self) -> f64 {
        let (r0, r1) = (self.start_rate_rad_s, self.rate_rad_s);
        let a = self.imperfections.accel_rad_s2;
        if !(a.is_finite() && a > 0.0) {
            return 0.0;
        }
        // Constant acceleration from r0 to r1: (r1² − r0²)/(2·a·sign(r1 − r0)).
        (r1 * r1 - r0 * r0) / (2.0 * a * (r1 - r0).signum())
    }

    /// How long the ramp takes, s.
    pub fn ramp_duration_s(&self) -> f64 {
        let a = self.imperfections.accel_rad_s2;
        if !(a.is_finite() && a > 0.0) {
            return 0.0;
        }
        (self.rate_rad_s - self.start_rate_rad_s).abs() / a
    }

    /// The same table turning steadily at the commanded rate from angle `angle_rad` (the
    /// ramp is over).
    pub fn steady_from(mut self, angle_rad: f64) -> Self {
        self.start_rate_rad_s = self.rate_rad_s;
        self.start_angle_rad = angle_rad;
        self
    }

    /// The perpendicular axis p (module docs).
    pub fn tilt_axis_block(&self) -> Unit<Vector3<f64>> {
        let e = self.axis_block.into_inner();
        for (i, v) in [Vector3::x(), Vector3::y(), Vector3::z()]
            .iter()
            .enumerate()
        {
            if (e - v).norm() < 1e-12 || (e + v).norm() < 1e-12 {
                return Unit::new_unchecked(Vector3::ith((i + 1) % 3, 1.0));
            }
        }
        let c = e.cross(&Vector3::x());
        let c = if c.norm() > 1e-6 {
            c
        } else {
            e.cross(&Vector3::y())
        };
        Unit::new_normalize(c)
    }
}

/// The table angle and rate at the latest sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableReadout {
    /// θ, rad, unwrapped (it keeps counting past 2π).
    pub angle_rad: f64,
    /// θ̇, rad/s.
    pub rate_rad_s: f64,
    /// The ramp is over: turning steadily at the commanded rate (or stopped).
    pub steady: bool,
}

/// The device side: integrates a [`TableMotion`] sample by sample.
#[derive(Debug, Clone)]
pub struct TurningTable {
    motion: TableMotion,
    p: Unit<Vector3<f64>>,
    base: MotionState,
    t_s: f64,
    steady_since_s: Option<f64>,
    angle_rad: f64,
    ramp_rate_rad_s: f64,
    rate_rad_s: f64,
}

impl TurningTable {
    /// Starts integrating `motion`; `base` carries the vibration to keep on every state.
    pub fn new(motion: TableMotion, base: MotionState) -> Self {
        let mut table = Self {
            p: motion.tilt_axis_block(),
            motion,
            base,
            t_s: 0.0,
            steady_since_s: None,
            angle_rad: motion.start_angle_rad,
            ramp_rate_rad_s: motion.start_rate_rad_s,
            rate_rad_s: motion.start_rate_rad_s,
        };
        if table.ramp_rate_rad_s == motion.rate_rad_s {
            table.steady_since_s = Some(0.0);
        }
        table
    }

    /// The angle, rate and whether the ramp is over.
    pub fn readout(&self) -> TableReadout {
        TableReadout {
            angle_rad: self.angle_rad,
            rate_rad_s: self.rate_rad_s,
            steady: self.steady_since_s.is_some(),
        }
    }

    /// The bump's rate and the tilt it left, at `t` s after steady.
    fn bump(&self) -> (f64, f64) {
        let (Some(b), Some(t0)) = (self.motion.imperfections.bump, self.steady_since_s) else {
            return (0.0, 0.0);
        };
        if !(b.duration_s > 0.0 && b.peak_rate_rad_s.is_finite()) {
            return (0.0, 0.0);
        }
        let x = (self.t_s - t0 - b.at_s) / b.duration_s;
        let pi = std::f64::consts::PI;
        if x <= 0.0 {
            (0.0, 0.0)
        } else if x < 1.0 {
            let a = b.peak_rate_rad_s;
            (
                a * (pi * x).sin(),
                a * b.duration_s / pi * (1.0 - (pi * x).cos()),
            )
        } else {
            (0.0, 2.0 * b.peak_rate_rad_s * b.duration_s / pi)
        }
    }

    /// Advances by `dt_s` and returns what the sensors feel then.
    pub fn step(&mut self, dt_s: f64) -> MotionState {
        let m = &self.motion;
        let imp = &m.imperfections;
        // The ramp: the base rate moves towards the commanded one at the table's acceleration.
        let target = m.rate_rad_s;
        let max_change = if imp.accel_rad_s2.is_finite() && imp.accel_rad_s2 > 0.0 {
            imp.accel_rad_s2 * dt_s
        } else {
            f64::INFINITY
        };
        let before = self.ramp_rate_rad_s;
        self.ramp_rate_rad_s = before + (target - before).clamp(-max_change, max_change);
        let rate = self.ramp_rate_rad_s
            * (1.0 + imp.ripple_fraction * (imp.ripple_per_rev * self.angle_rad).sin());
        self.angle_rad += rate * dt_s;
        self.rate_rad_s = rate;
        self.t_s += dt_s;
        if self.steady_since_s.is_none() && self.ramp_rate_rad_s == target {
            self.steady_since_s = Some(self.t_s);
        }
        self.state()
    }

    /// What the sensors feel at the current angle.
    pub fn state(&self) -> MotionState {
        let m = &self.motion;
        let e = m.axis_block;
        let (bump_rate, bump_tilt) = self.bump();
        let wobble = m.imperfections.wobble_rad;
        let tilt = wobble * self.angle_rad.sin() + bump_tilt;
        let tilt_rate = wobble * self.angle_rad.cos() * self.rate_rad_s + bump_rate;
        let r_tilt = Rotation3::from_axis_angle(&self.p, -tilt);
        let c = r_tilt * Rotation3::from_axis_angle(&e, -self.angle_rad) * m.c_start;
        let relative =
            self.p.into_inner() * tilt_rate + r_tilt * (e.into_inner() * self.rate_rad_s);
        let still = MotionState::resting(&c, &m.site);
        MotionState {
            angular_rate_block_rad_s: still.angular_rate_block_rad_s + relative,
            table: None,
            ..self.base.with_static(still)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::block::EARTH_RATE_RAD_S;
    use crate::mock::motion::rest_c_block_from_ned;

    fn site(latitude_deg: f64) -> MotionSite {
        MotionSite {
            latitude_deg,
            local_g_mps2: 9.81,
        }
    }

    fn motion(rate_rad_s: f64, latitude_deg: f64) -> TableMotion {
        TableMotion {
            c_start: rest_c_block_from_ned(),
            axis_block: Vector3::z_axis(),
            rate_rad_s,
            start_rate_rad_s: rate_rad_s,
            start_angle_rad: 0.0,
            site: site(latitude_deg),
            imperfections: TableImperfections::default(),
        }
    }

    /// Mean felt rate over `n` samples at `fs` Hz.
    fn mean_rate(table: &mut TurningTable, n: usize, fs: f64) -> Vector3<f64> {
        (0..n)
            .map(|_| table.step(1.0 / fs).angular_rate_block_rad_s)
            .sum::<Vector3<f64>>()
            / n as f64
    }

    #[test]
    fn the_horizontal_earth_rate_turns_in_the_block_frame_and_averages_out_over_a_turn() {
        for lat in [0.0, 48.0, 70.0] {
            let rate = 10f64.to_radians();
            let mut table =
                TurningTable::new(motion(rate, lat), MotionState::at_rest(&Default::default()));
            let fs = 1000.0;
            let n = (std::f64::consts::TAU / rate * fs).round() as usize;
            let mut peak = 0.0f64;
            let mut sum = Vector3::zeros();
            for _ in 0..n {
                let w = table.step(1.0 / fs).angular_rate_block_rad_s;
                peak = peak.max(w.x.hypot(w.y));
                sum += w;
            }
            let mean = sum / n as f64;
            let phi = f64::to_radians(lat);
            let horizontal = EARTH_RATE_RAD_S * phi.cos();
            // Across the axis: the full horizontal Earth rate, turning.
            assert!(
                (peak - horizontal).abs() < 1e-12,
                "lat {lat}: {peak} vs {horizontal}"
            );
            // Over one turn it averages out (to the quantisation of the last sample).
            assert!(
                mean.xy().norm() < 1e-3 * horizontal.max(1e-9),
                "lat {lat}: {mean}"
            );
            // Along the axis: table rate + vertical Earth rate (Z up).
            assert!((mean.z - rate - EARTH_RATE_RAD_S * phi.sin()).abs() < 1e-12);
            // Gravity stays along the axis.
            let f = table.state().specific_force_block_mps2;
            assert!((f - Vector3::new(0.0, 0.0, 9.81)).norm() < 1e-12);
            assert!((table.readout().angle_rad - std::f64::consts::TAU).abs() < rate / fs);
        }
    }

    #[test]
    fn a_ramp_takes_rate_over_accel_and_sweeps_its_angle() {
        let mut m = motion(30f64.to_radians(), 48.0);
        m.start_rate_rad_s = 0.0;
        let expect_s = m.ramp_duration_s();
        let expect_angle = m.ramp_angle_rad();
        assert!((expect_s - 0.3).abs() < 1e-12);
        let mut table = TurningTable::new(m, MotionState::at_rest(&Default::default()));
        assert!(!table.readout().steady);
        let mut n = 0;
        while !table.readout().steady {
            table.step(1e-3);
            n += 1;
        }
        assert_eq!(n, 300);
        assert!((table.readout().angle_rad - expect_angle).abs() < 30f64.to_radians() * 1e-3);
        // Stopping: the same ramp down, then the block rests where the table stopped.
        let stop = TableMotion {
            rate_rad_s: 0.0,
            start_rate_rad_s: table.readout().rate_rad_s,
            start_angle_rad: table.readout().angle_rad,
            ..m
        };
        let mut table = TurningTable::new(stop, MotionState::at_rest(&Default::default()));
        for _ in 0..400 {
            table.step(1e-3);
        }
        assert!(table.readout().steady && table.readout().rate_rad_s == 0.0);
    }

    #[test]
    fn wobble_and_ripple_show_once_per_turn_and_average_out() {
        let rate = 20f64.to_radians();
        let mut m = motion(rate, 48.0);
        m.imperfections.wobble_rad = 1e-4;
        m.imperfections.ripple_fraction = 1e-3;
        let mut table = TurningTable::new(m, MotionState::at_rest(&Default::default()));
        let fs = 1000.0;
        let n = (std::f64::consts::TAU / rate * fs).round() as usize;
        let states: Vec<MotionState> = (0..n).map(|_| table.step(1.0 / fs)).collect();
        let fx: Vec<f64> = states
            .iter()
            .map(|s| s.specific_force_block_mps2.x)
            .collect();
        let fy: Vec<f64> = states
            .iter()
            .map(|s| s.specific_force_block_mps2.y)
            .collect();
        // Tilt ε about Y (p for e = Z) moves g·ε onto X, once per turn.
        let amplitude = fx.iter().chain(&fy).fold(0.0f64, |a, x| a.max(x.abs()));
        assert!((amplitude - 9.81 * 1e-4).abs() < 1e-6, "{amplitude}");
        let wz: Vec<f64> = states
            .iter()
            .map(|s| s.angular_rate_block_rad_s.z)
            .collect();
        let spread = wz.iter().cloned().fold(f64::MIN, f64::max)
            - wz.iter().cloned().fold(f64::MAX, f64::min);
        assert!(
            (spread - 2.0 * rate * 1e-3).abs() < 1e-3 * rate * 1e-3 * 10.0,
            "{spread}"
        );
        let mean = mean_rate(
            &mut TurningTable::new(m, MotionState::at_rest(&Default::default())),
            n,
            fs,
        );
        assert!((mean.z - rate - EARTH_RATE_RAD_S * 48f64.to_radians().sin()).abs() < 1e-6 * rate);
    }

    #[test]
    fn a_bump_tilts_the_block_after_the_table_is_steady() {
        let mut m = motion(10f64.to_radians(), 48.0);
        m.imperfections.bump = Some(TableBump {
            at_s: 0.5,
            duration_s: 0.1,
            peak_rate_rad_s: 0.01,
        });
        let mut table = TurningTable::new(m, MotionState::at_rest(&Default::default()));
        let states: Vec<MotionState> = (0..1000).map(|_| table.step(1e-3)).collect();
        let peak = states
            .iter()
            .map(|s| s.angular_rate_block_rad_s.x.abs())
            .fold(0.0, f64::max);
        assert!((peak - 0.01).abs() < 1e-4, "{peak}");
        let tilt = 2.0 * 0.01 * 0.1 / std::f64::consts::PI;
        let f = states[999].specific_force_block_mps2;
        assert!((f.xy().norm() - 9.81 * tilt.sin()).abs() < 1e-6, "{f}");
        assert!(states[400].specific_force_block_mps2.xy().norm() < 1e-12);
    }
}
