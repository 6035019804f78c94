//! `strapcal fit accel|gyro --input FILE.csv`: the sensor-level fits, offline, from recorded
//! segments in the CSV of [`crate::sensor_csv`] (`docs/sensor-csv.md`); and the sensor half
//! of `strapcal export RUN_ID --samples FILE.csv`. (`strapcal fit thermal` is in
//! [`crate::cli::thermal`].)
//!
//! Every segment's rows are averaged ([`SegmentAccumulator`] → [`SegmentMean`]); the
//! segments marked `fit` are fitted; residuals are computed for every segment the fit can
//! predict (accelerometers: static segments; gyros: all): for `fit` segments they are fit
//! residuals, for `verify` segments verification residuals (the check at positions kept out
//! of the fit). The site (latitude, height, gravity) comes from the flags, else from the
//! CSV's metadata comments, else from `Site::default()` and its normal gravity.
//!
//! Before the fit every segment is checked for physical plausibility, after it the χ²
//! ([`checks`]); implausible input is refused unless `--force`.

mod checks;
mod table;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Vector3;
use serde::Serialize;
use strapcal_procedures::sensor::segments::{
    SegmentAccumulator, SegmentMean, SegmentUse, accel_observations, accel_residual,
    gyro_observations, gyro_residual, whole_turns_u_rad_per_s,
};
use strapcal_procedures::sensor::{
    AccelFitConfig, AccelModel, DEG_PER_H_PER_RAD_PER_S, GSensitivityModel, GyroFitConfig,
    MG_PER_M_PER_S2, NoiseSource, SensorModel, Site, accel_measurements, fit_accelerometers,
    fit_gyros, gyro_measurements,
};

use self::checks::{Segments, check_residual_noise, chi_squared_finding, settle};
use self::table::{header, parameter_table, residual_table};
use crate::sensor_csv::export::{RunSegments, run_samples};
use crate::sensor_csv::{CsvMetadata, SensorCsv, read_segments, write_segments};
use crate::storage::{AccelerometerEstimateView, GyroEstimateView, ResidualView, Store};

/// `strapcal fit` subcommands.
#[derive(Debug, Subcommand)]
pub enum FitCommand {
    /// Fit the accelerometer model f = S·a + b (+ χ·a·a⊥) to the static segments.
    Accel {
        /// Options shared with `fit gyro`.
        #[command(flatten)]
        common: CommonArgs,
        /// Fit the 15-parameter model with pendulosity χ (A⊥ of X, Y, Z = Y, Z, X); needs
        /// tilted fit positions.
        #[arg(long)]
        pendulosity: bool,
    },
    /// Fit the gyro model ω = M·ω + b + G·a to the static and rate-table segments.
    Gyro {
        /// Options shared with `fit accel`.
        #[command(flatten)]
        common: CommonArgs,
        /// Full 3×3 g-sensitivity G or only its diagonal.
        #[arg(long, value_enum, default_value_t = GSensitivityArg::Full)]
        g_sensitivity: GSensitivityArg,
    },
    /// Re-fit a thermal set's models from its points (JSON of `strapcal coefficients` or a
    /// stored set; docs/thermal.md).
    Thermal(crate::cli::thermal::FitThermalArgs),
}

/// Options of both fits.
#[derive(Debug, Args)]
pub struct CommonArgs {
    /// The recorded segments (CSV, docs/sensor-csv.md).
    #[arg(long)]
    pub input: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = FitFormat::Text)]
    pub format: FitFormat,
    /// Station latitude, degrees north [default: the CSV's `# latitude_deg`, else 55.0].
    #[arg(long, allow_negative_numbers = true)]
    pub latitude_deg: Option<f64>,
    /// Station height above the WGS-84 ellipsoid, m [default: the CSV's `# height_m`, else
    /// 219.0].
    #[arg(long, allow_negative_numbers = true)]
    pub height_m: Option<f64>,
    /// Local gravity, m/s² [default: the CSV's `# gravity_mps2`, else the WGS-84 normal
    /// gravity at the site].
    #[arg(long)]
    pub gravity_mps2: Option<f64>,
    /// σ² of the covariance: the averaging's uncertainties as given, or scaled by the
    /// residuals (Birge ratio; needs at least 10 degrees of freedom per axis).
    #[arg(long, value_enum, default_value_t = NoiseArg::Given)]
    pub noise: NoiseArg,
    /// Fit even implausible input (a specific force far from local g, a rate far from its
    /// table rate, a χ² far above its degrees of freedom): the findings become warnings on
    /// stderr and the exit status is 0.
    #[arg(long)]
    pub force: bool,
}

/// `--format` of `strapcal fit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FitFormat {
    /// A readable table in datasheet units.
    Text,
    /// `{"accelerometer": …}` or `{"gyro": …}` (the versioned coefficient JSON).
    Json,
}

/// `--g-sensitivity`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GSensitivityArg {
    /// Full 3×3 G (21 parameters).
    Full,
    /// Diagonal G (15 parameters).
    PerAxis,
}

/// `--noise`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NoiseArg {
    /// σ² = 1: the uncertainties of the segment means as computed.
    Given,
    /// σ² = χ²/(n − p) per axis.
    Residuals,
}

impl From<NoiseArg> for NoiseSource {
    fn from(n: NoiseArg) -> Self {
        match n {
            NoiseArg::Given => NoiseSource::Given,
            NoiseArg::Residuals => NoiseSource::Residuals,
        }
    }
}

#[derive(Serialize)]
struct AccelOutput<'a> {
    accelerometer: &'a AccelerometerEstimateView,
}

#[derive(Serialize)]
struct GyroOutput<'a> {
    gyro: &'a GyroEstimateView,
}

/// Runs `strapcal fit …` and prints the result to stdout.
pub fn run(command: FitCommand) -> anyhow::Result<ExitCode> {
    match command {
        FitCommand::Thermal(args) => return crate::cli::thermal::fit_thermal_file(&args),
        FitCommand::Accel {
            common,
            pendulosity,
        } => {
            let model = if pendulosity {
                AccelModel::PENDULOSITY_CYCLIC
            } else {
                AccelModel::Linear
            };
            let (view, table) = fit_accel_file(&common, model)?;
            match common.format {
                FitFormat::Json => println!(
                    "{}",
                    serde_json::to_string_pretty(&AccelOutput {
                        accelerometer: &view
                    })?
                ),
                FitFormat::Text => print!("{table}"),
            }
        }
        FitCommand::Gyro {
            common,
            g_sensitivity,
        } => {
            let g = match g_sensitivity {
                GSensitivityArg::Full => GSensitivityModel::Full,
                GSensitivityArg::PerAxis => GSensitivityModel::PerAxis,
            };
            let (view, table) = fit_gyro_file(&common, g)?;
            match common.format {
                FitFormat::Json => println!(
                    "{}",
                    serde_json::to_string_pretty(&GyroOutput { gyro: &view })?
                ),
                FitFormat::Text => print!("{table}"),
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Reads and parses a sensor CSV file; errors name the file, line and column.
pub fn read_file(path: &Path) -> anyhow::Result<SensorCsv> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    read_segments(std::io::BufReader::new(file))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The site and gravity of a fit: flags, else metadata, else the defaults.
fn site_of(common: &CommonArgs, meta: &CsvMetadata) -> anyhow::Result<(Site, f64)> {
    let default = Site::default();
    let site = Site {
        latitude_deg: common
            .latitude_deg
            .or(meta.latitude_deg)
            .unwrap_or(default.latitude_deg),
        height_m: common
            .height_m
            .or(meta.height_m)
            .unwrap_or(default.height_m),
    };
    let normal = site
        .gravity_m_per_s2()
        .with_context(|| format!("site {}° N, {} m", site.latitude_deg, site.height_m))?;
    let g = common.gravity_mps2.or(meta.gravity_mps2).unwrap_or(normal);
    if !(g.is_finite() && g > 0.0) {
        bail!("gravity must be a positive number of m/s² (got {g})");
    }
    Ok((site, g))
}

/// Averages every segment of `csv` (read from `path`). With `# sample_rate_hz` a rate
/// segment's scatter is taken after the turning Earth rate and its mean gets the
/// whole-revolution term, as in the station (`station::sensor_run`); without it the raw
/// scatter (larger on a real table: a conservative uncertainty).
fn means(path: &Path, csv: &SensorCsv, site: &Site) -> anyhow::Result<Vec<SegmentMean>> {
    let meta = &csv.metadata;
    csv.segments
        .iter()
        .zip(&csv.lines)
        .map(|(s, lines)| {
            let mut acc = match meta.sample_rate_hz {
                Some(rate) => SegmentAccumulator::for_segment(
                    &s.spec,
                    rate,
                    meta.dwell_samples.unwrap_or(s.samples.len() as u64),
                ),
                None => SegmentAccumulator::new(),
            };
            for x in &s.samples {
                acc.push(
                    &Vector3::new(x[0], x[1], x[2]),
                    &Vector3::new(x[3], x[4], x[5]),
                );
            }
            let mut mean = acc.finish(s.spec).map_err(|e| {
                anyhow::anyhow!("{}: segment {} ({lines}): {e}", path.display(), s.spec.id)
            })?;
            if let Some(rate) = meta.sample_rate_hz {
                let swept = mean.samples as f64 * s.spec.table_rate_block_rad_per_s.norm() / rate;
                let turns = (swept / std::f64::consts::TAU).round().max(1.0);
                mean.u_turns_rate_rad_per_s = whole_turns_u_rad_per_s(
                    &s.spec.table_rate_block_rad_per_s,
                    site,
                    mean.samples,
                    rate,
                    turns,
                    meta.table_rate_u_ppm.unwrap_or(0.0) * 1e-6,
                );
            }
            Ok(mean)
        })
        .collect()
}

/// Indices into `means` of the `fit` segments that pass `keep`, in order (the observation
/// lists' order).
fn indices(means: &[SegmentMean], keep: impl Fn(&SegmentMean) -> bool) -> Vec<usize> {
    (0..means.len())
        .filter(|&i| means[i].spec.use_ == SegmentUse::Fit && keep(&means[i]))
        .collect()
}

/// `fit accel` on the file of `common`: the JSON view and the text table.
pub fn fit_accel_file(
    common: &CommonArgs,
    model: AccelModel,
) -> anyhow::Result<(AccelerometerEstimateView, String)> {
    let path = &common.input;
    let csv = read_file(path)?;
    let (site, g) = site_of(common, &csv.metadata)?;
    let means = means(path, &csv, &site)?;
    let segments = Segments {
        means: &means,
        lines: &csv.lines,
    };
    let limits = SensorModel::default();
    settle(path, &segments.accel_findings(g, &limits), common.force)?;
    let fit_index = indices(&means, |m| m.spec.is_static());
    let observations = accel_observations(&means, SegmentUse::Fit);
    let est = fit_accelerometers(
        &observations,
        &AccelFitConfig {
            gravity_m_per_s2: g,
            model,
            noise: common.noise.into(),
        },
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "{}: accelerometer fit of {} static fit segment(s): {}",
            path.display(),
            observations.len(),
            segments.locate(&e, &[("accelerometer position", &fit_index)])
        )
    })?;
    check_residual_noise(path, est.noise, est.degrees_of_freedom, "accelerometer")?;
    let chi2 = chi_squared_finding(
        &est.chi_squared,
        est.degrees_of_freedom,
        est.noise,
        "accelerometer",
        "a static position mislabelled, the block moving during a segment, or a wrong gravity?",
    );
    settle(path, chi2.as_slice(), common.force)?;
    let residuals: Vec<ResidualView> = means
        .iter()
        .filter(|m| m.spec.is_static())
        .map(|m| ResidualView::new(&accel_residual(&est, m, g), m.spec.use_, "m/s²"))
        .collect();
    let view = AccelerometerEstimateView::new(&est, g, residuals);
    let mut t = header(path, &csv, &site, g);
    t.push_str(&format!(
        "accelerometer model {}, {} static fit segment(s), {} d.o.f. per axis, noise {}\n\n",
        view.model,
        observations.len(),
        view.degrees_of_freedom,
        view.noise
    ));
    parameter_table(
        &mut t,
        accel_measurements(&est, &SensorModel::default())
            .iter()
            .map(|m| (m.name.as_str(), m.value, m.u, m.unit.as_str())),
    );
    t.push_str(&format!(
        "χ² per axis: {:.3} {:.3} {:.3}\n\n",
        view.chi_squared[0], view.chi_squared[1], view.chi_squared[2]
    ));
    residual_table(&mut t, &view.residuals, MG_PER_M_PER_S2, "mg");
    Ok((view, t))
}

/// `fit gyro` on the file of `common`: the JSON view and the text table.
pub fn fit_gyro_file(
    common: &CommonArgs,
    g_sensitivity: GSensitivityModel,
) -> anyhow::Result<(GyroEstimateView, String)> {
    let path = &common.input;
    let csv = read_file(path)?;
    let (site, g) = site_of(common, &csv.metadata)?;
    let means = means(path, &csv, &site)?;
    let segments = Segments {
        means: &means,
        lines: &csv.lines,
    };
    let limits = SensorModel::default();
    settle(
        path,
        &segments.gyro_findings(&site, g, &limits),
        common.force,
    )?;
    let static_index = indices(&means, |m| m.spec.is_static());
    let rate_index = indices(&means, |m| !m.spec.is_static());
    let (statics, rates) = gyro_observations(&means, SegmentUse::Fit);
    let est = fit_gyros(
        &statics,
        &rates,
        &GyroFitConfig {
            site,
            g_sensitivity,
            noise: common.noise.into(),
        },
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "{}: gyro fit of {} static and {} rate fit segment(s): {}",
            path.display(),
            statics.len(),
            rates.len(),
            segments.locate(
                &e,
                &[
                    ("gyro static position", &static_index),
                    ("gyro rate segment", &rate_index)
                ]
            )
        )
    })?;
    check_residual_noise(path, est.noise, est.degrees_of_freedom, "gyro")?;
    let chi2 = chi_squared_finding(
        &est.chi_squared,
        est.degrees_of_freedom,
        est.noise,
        "gyro",
        "table rate in °/s? a segment's position or table rate mislabelled?",
    );
    settle(path, chi2.as_slice(), common.force)?;
    let residuals: Vec<ResidualView> = means
        .iter()
        .map(|m| ResidualView::new(&gyro_residual(&est, m, &site, g), m.spec.use_, "rad/s"))
        .collect();
    let view = GyroEstimateView::new(&est, &site, residuals);
    let mut t = header(path, &csv, &site, g);
    t.push_str(&format!(
        "gyro g-sensitivity {}, {} static + {} rate fit segment(s), {} d.o.f. per axis, noise {}\n\n",
        view.g_sensitivity_model,
        statics.len(),
        rates.len(),
        view.degrees_of_freedom,
        view.noise
    ));
    parameter_table(
        &mut t,
        gyro_measurements(&est, &SensorModel::default())
            .iter()
            .map(|m| (m.name.as_str(), m.value, m.u, m.unit.as_str())),
    );
    t.push_str(&format!(
        "χ² per axis: {:.3} {:.3} {:.3}\n\n",
        view.chi_squared[0], view.chi_squared[1], view.chi_squared[2]
    ));
    residual_table(&mut t, &view.residuals, DEG_PER_H_PER_RAD_PER_S, "°/h");
    Ok((view, t))
}

/// `strapcal export RUN_ID --samples FILE`: a run with sensor segments is written as the
/// sensor CSV (metadata from the run: serial, run id, and the site of a `[sensors]` section
/// of its stored configuration); a noise run as its recording
/// ([`crate::noise_export::export_samples`], streamed); any other run is an error naming it.
pub async fn export_samples(
    store: &Store,
    run_id: i64,
    path: &Path,
    db: &Path,
) -> anyhow::Result<ExitCode> {
    let Some(RunSegments { metadata, segments }) = run_samples(store, run_id).await? else {
        return crate::noise_export::export_samples(store, run_id, path, db).await;
    };
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    write_segments(std::io::BufWriter::new(file), &metadata, &segments)
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "strapcal: wrote {} sensor segment(s), {} samples of run {run_id} to {}",
        segments.len(),
        segments.iter().map(|s| s.samples.len()).sum::<usize>(),
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}
