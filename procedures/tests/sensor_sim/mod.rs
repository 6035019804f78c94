//! A simulated sensor block for the sensor-level Monte Carlo tests: accelerometer and gyro
//! errors drawn uniformly over the A-30 / DNG-15 datasheet ranges (method notes §1), white
//! Gaussian noise on the averaged readings.
//!
//! Every simulator is seeded from a value the test prints, so a failure can be replayed.

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use strapcal_procedures::sensor::earth::gravity_dir_block;
use strapcal_procedures::sensor::{
    AccelObservation, GyroRateObservation, GyroStaticObservation, Parameter, RateSegment,
    STANDARD_GRAVITY_M_PER_S2 as G0, Site,
};

/// rad/s per °/h.
pub const RAD_PER_S_PER_DEG_PER_H: f64 = std::f64::consts::PI / 180.0 / 3600.0;

/// Noise of one position's averaged specific force, per axis: 10 µg.
pub const ACCEL_NOISE_M_PER_S2: f64 = 10e-6 * G0;
/// Noise of one position's / segment's averaged rate, per axis: 0.05 °/h.
pub const GYRO_NOISE_RAD_PER_S: f64 = 0.05 * RAD_PER_S_PER_DEG_PER_H;

/// A seeded generator.
pub fn rng(seed: u64) -> SmallRng {
    SmallRng::seed_from_u64(seed)
}

/// One standard-normal draw.
pub fn normal(rng: &mut SmallRng) -> f64 {
    rng.sample(StandardNormal)
}

fn uniform(rng: &mut SmallRng, half_width: f64) -> f64 {
    rng.random_range(-half_width..half_width)
}

/// The true accelerometer errors of one simulated block.
pub struct TrueAccel {
    /// S: 1 ± 100 ppm on the diagonal, ±1 mrad off it.
    pub s: Matrix3<f64>,
    /// b: ±10 mg, m/s².
    pub b: Vector3<f64>,
    /// χ: ±50 µg/g², s²/m.
    pub chi: Vector3<f64>,
    /// ⊥(i).
    pub perp: [usize; 3],
}

impl TrueAccel {
    /// Draws datasheet-range errors (χ: ±50 µg/g², not on the datasheet).
    pub fn draw(rng: &mut SmallRng) -> Self {
        let s = Matrix3::from_fn(|i, j| {
            if i == j {
                1.0 + uniform(rng, 100e-6)
            } else {
                uniform(rng, 1e-3)
            }
        });
        let b = Vector3::from_fn(|_, _| uniform(rng, 10e-3 * G0));
        let chi = Vector3::from_fn(|_, _| uniform(rng, 50e-6 / G0));
        Self {
            s,
            b,
            chi,
            perp: [1, 2, 0],
        }
    }

    /// The parameter vector in the fit's order (S row-major, b, χ if `with_chi`).
    pub fn params(&self, with_chi: bool) -> Vec<f64> {
        let mut v: Vec<f64> = (0..9).map(|k| self.s[(k / 3, k % 3)]).collect();
        v.extend(self.b.iter());
        if with_chi {
            v.extend(self.chi.iter());
        }
        v
    }

    /// The averaged reading in a static position with gravity direction `d`.
    pub fn measure(&self, rng: &mut SmallRng, d: &Vector3<f64>, g: f64) -> AccelObservation {
        let a = -g * d;
        let mut f = self.s * a + self.b;
        for i in 0..3 {
            f[i] += self.chi[i] * a[i] * a[self.perp[i]] + ACCEL_NOISE_M_PER_S2 * normal(rng);
        }
        AccelObservation {
            gravity_dir_block: *d,
            mean_specific_force_m_per_s2: f,
            u_mean_m_per_s2: Vector3::repeat(ACCEL_NOISE_M_PER_S2),
        }
    }

    /// Readings at every position of `positions`.
    pub fn measure_all(
        &self,
        rng: &mut SmallRng,
        positions: &[Rotation3<f64>],
        g: f64,
    ) -> Vec<AccelObservation> {
        positions
            .iter()
            .map(|c| self.measure(rng, &gravity_dir_block(c), g))
            .collect()
    }
}

/// The true gyro errors of one simulated block.
pub struct TrueGyro {
    /// M: 1 ± 7.25 % on the diagonal, ±1 mrad off it.
    pub m: Matrix3<f64>,
    /// b: ±45 °/h, rad/s.
    pub b: Vector3<f64>,
    /// G: ±5 (°/h)/g every element, (rad/s)/(m/s²).
    pub g_sens: Matrix3<f64>,
}

impl TrueGyro {
    /// Draws datasheet-range errors; `full_g`: off-diagonal G too (else diagonal only).
    pub fn draw(rng: &mut SmallRng, full_g: bool) -> Self {
        let m = Matrix3::from_fn(|i, j| {
            if i == j {
                1.0 + uniform(rng, 50.0 / 690.0)
            } else {
                uniform(rng, 1e-3)
            }
        });
        let b = Vector3::from_fn(|_, _| uniform(rng, 45.0 * RAD_PER_S_PER_DEG_PER_H));
        let g_sens = Matrix3::from_fn(|i, j| {
            if i == j || full_g {
                uniform(rng, 5.0 * RAD_PER_S_PER_DEG_PER_H / G0)
            } else {
                0.0
            }
        });
        Self { m, b, g_sens }
    }

    /// The parameter vector in the fit's order (M row-major, b, G row-major or diagonal).
    pub fn params(&self, full_g: bool) -> Vec<f64> {
        let mut v: Vec<f64> = (0..9).map(|k| self.m[(k / 3, k % 3)]).collect();
        v.extend(self.b.iter());
        if full_g {
            v.extend((0..9).map(|k| self.g_sens[(k / 3, k % 3)]));
        } else {
            v.extend((0..3).map(|i| self.g_sens[(i, i)]));
        }
        v
    }

    fn reading(&self, rng: &mut SmallRng, omega: &Vector3<f64>, a: &Vector3<f64>) -> Vector3<f64> {
        let clean = self.m * omega + self.b + self.g_sens * a;
        clean + Vector3::from_fn(|_, _| GYRO_NOISE_RAD_PER_S * normal(rng))
    }

    /// The averaged reading in a static position (the block senses the Earth rate).
    pub fn measure_static(
        &self,
        rng: &mut SmallRng,
        site: &Site,
        c: &Rotation3<f64>,
    ) -> GyroStaticObservation {
        let g = site.gravity_m_per_s2().unwrap();
        let omega = site.earth_rate_block_rad_per_s(c);
        let a = -g * gravity_dir_block(c);
        GyroStaticObservation {
            c_block_from_ned: *c,
            mean_rate_rad_per_s: self.reading(rng, &omega, &a),
            u_mean_rad_per_s: Vector3::repeat(GYRO_NOISE_RAD_PER_S),
        }
    }

    /// The reading averaged over whole revolutions of a rate-table segment: table rate plus
    /// the vertical Earth rate (the horizontal part averages out).
    pub fn measure_rate(
        &self,
        rng: &mut SmallRng,
        site: &Site,
        seg: &RateSegment,
    ) -> GyroRateObservation {
        let g = site.gravity_m_per_s2().unwrap();
        let omega =
            seg.table_rate_block_rad_per_s - site.earth_rate_up_rad_per_s() * seg.gravity_dir_block;
        let a = -g * seg.gravity_dir_block;
        GyroRateObservation {
            table_rate_block_rad_per_s: seg.table_rate_block_rad_per_s,
            gravity_dir_block: seg.gravity_dir_block,
            mean_rate_rad_per_s: self.reading(rng, &omega, &a),
            u_mean_rad_per_s: Vector3::repeat(GYRO_NOISE_RAD_PER_S),
        }
    }
}

/// Pooled z = (estimate − truth)/u statistics.
#[derive(Default)]
pub struct ZStats {
    /// Number of z values.
    pub n: usize,
    /// Σ z².
    pub sum_z2: f64,
    /// Σ z.
    pub sum_z: f64,
    /// How many had |z| ≤ 1.96.
    pub covered: usize,
    /// The largest |z| and the seed it came from.
    pub worst: (f64, u64),
}

impl ZStats {
    /// Adds every parameter of one fit.
    pub fn push(&mut self, seed: u64, est: &[Parameter], truth: &[f64]) {
        assert_eq!(est.len(), truth.len(), "seed {seed}: parameter count");
        for (p, t) in est.iter().zip(truth) {
            assert!(
                p.u > 0.0 && p.u.is_finite(),
                "seed {seed}: {} has u = {}",
                p.name,
                p.u
            );
            let z = (p.value - t) / p.u;
            self.n += 1;
            self.sum_z2 += z * z;
            self.sum_z += z;
            if z.abs() <= 1.959_964 {
                self.covered += 1;
            }
            if z.abs() > self.worst.0 {
                self.worst = (z.abs(), seed);
            }
        }
    }

    /// Mean z².
    pub fn mean_z2(&self) -> f64 {
        self.sum_z2 / self.n as f64
    }

    /// Fraction of 95 % intervals (k = 1.96) that cover the truth.
    pub fn coverage(&self) -> f64 {
        self.covered as f64 / self.n as f64
    }

    /// Asserts the honesty criteria and prints the figures.
    pub fn check(&self, label: &str, seeds: std::ops::Range<u64>) {
        println!(
            "{label}: n = {} z values, mean z² = {:.3}, mean z = {:.3}, 95 % coverage = {:.2} %, worst |z| = {:.2} (seed {})",
            self.n,
            self.mean_z2(),
            self.sum_z / self.n as f64,
            100.0 * self.coverage(),
            self.worst.0,
            self.worst.1
        );
        assert!(
            (0.7..=1.4).contains(&self.mean_z2()),
            "{label}: mean z² = {} outside [0.7, 1.4] (seeds {seeds:?}, worst seed {})",
            self.mean_z2(),
            self.worst.1
        );
        assert!(
            (0.93..=0.97).contains(&self.coverage()),
            "{label}: coverage {} outside [0.93, 0.97] (seeds {seeds:?}, worst seed {})",
            self.coverage(),
            self.worst.1
        );
    }
}

/// The Cramér–Rao bound of linear Gaussian least squares with equal noise σ on every
/// observation, computed independently of the crate: σ²·(AᵀA)⁻¹ by plain matrix inversion.
pub fn crb(design: &DMatrix<f64>, sigma: f64) -> DMatrix<f64> {
    let info = design.transpose() * design;
    info.try_inverse().expect("design has full rank") * (sigma * sigma)
}

/// Pools (estimate − truth)² / CRB over seeds and parameters of one group.
#[derive(Default)]
pub struct CrbRatio {
    /// Σ err²/CRB.
    pub sum: f64,
    /// Count.
    pub n: usize,
}

impl CrbRatio {
    /// Adds one parameter's error with its bound (variance).
    pub fn push(&mut self, err: f64, bound_variance: f64) {
        self.sum += err * err / bound_variance;
        self.n += 1;
    }

    /// Empirical variance / CRB.
    pub fn ratio(&self) -> f64 {
        self.sum / self.n as f64
    }

    /// Asserts 0.9 ≤ ratio ≤ 1.1 and prints it.
    pub fn check(&self, label: &str, seeds: std::ops::Range<u64>) {
        println!(
            "{label}: empirical variance / CRB = {:.3} (n = {})",
            self.ratio(),
            self.n
        );
        assert!(
            (0.9..=1.1).contains(&self.ratio()),
            "{label}: variance/CRB = {} outside [0.9, 1.1] (seeds {seeds:?})",
            self.ratio()
        );
    }
}
