//! `strapcal compensate SERIAL --temperature T` (a block's parameters at T, with u, from its
//! current thermal set) and `strapcal fit thermal --input FILE` (the thermal models re-fitted
//! offline from a stored set's points, e.g. with another order criterion).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use strapcal_drivers::SerialNumber;
use strapcal_procedures::thermal::{
    Criterion, OrderChoice, ParameterName, ThermalFitConfig, fit_thermal, verify_held_out,
};

use super::args::Format;
use crate::storage::{CompensationView, NamedEvaluation, Store, ThermalGroupView, ThermalSetView};

/// Prints `serial`'s parameters at `temperature_c`; exit 1 with the reason for an unknown
/// serial, a block without a thermal set or a temperature outside its calibrated range.
pub async fn compensate(
    store: &Store,
    serial: &SerialNumber,
    temperature_c: f64,
    format: Format,
    db: &Path,
) -> anyhow::Result<ExitCode> {
    let Some(record) = store.current_thermal_set(serial).await? else {
        if store.device_exists(serial).await? {
            eprintln!(
                "error: block {serial} has no thermal set (no `thermal` run has passed) in {}",
                db.display()
            );
        } else {
            eprintln!("error: no block with serial {serial} in {}", db.display());
        }
        return Ok(ExitCode::from(1));
    };
    let view = match record.set.compensate(temperature_c) {
        Ok(view) => view,
        Err(e) => {
            eprintln!(
                "error: block {serial}, thermal set of run {}: {e}",
                record.run_id
            );
            return Ok(ExitCode::from(1));
        }
    };
    match format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&view)?),
        Format::Table => print!(
            "{}",
            compensation_table(serial, record.run_id, &record.set, &view)
        ),
    }
    Ok(ExitCode::SUCCESS)
}

/// The parameters at one temperature, one row each.
pub fn compensation_table(
    serial: &SerialNumber,
    run_id: i64,
    set: &ThermalSetView,
    view: &CompensationView,
) -> String {
    let mut out = format!(
        "{serial} at {} °C (thermal set of run {run_id}, calibrated {:.2} … {:.2} °C, T0 = {} °C)\n",
        view.temperature_c, set.range_c[0], set.range_c[1], set.t0_c
    );
    for (title, eval) in [
        ("accelerometers", &view.accelerometer),
        ("gyros", &view.gyro),
        ("channels", &view.channels),
    ] {
        out.push_str(&format!(
            "\n{title}\n{:<14} {:>16} {:>12} {:>14}  unit\n",
            "parameter", "value", "u (k=1)", "d/dT per °C"
        ));
        out.push_str(&rows(eval));
    }
    out
}

fn rows(eval: &NamedEvaluation) -> String {
    let e = &eval.evaluation;
    (0..eval.names.len())
        .map(|i| {
            format!(
                "{:<14} {:>16.9e} {:>12.3e} {:>14.3e}  {}\n",
                eval.names[i], e.values[i], e.u[i], e.slope_per_c[i], eval.units[i]
            )
        })
        .collect()
}

/// `strapcal fit thermal` flags.
#[derive(Debug, Args)]
pub struct FitThermalArgs {
    /// A thermal set as JSON: the output of `strapcal coefficients SERIAL` (its `thermal`)
    /// or of this command.
    #[arg(long)]
    pub input: PathBuf,
    /// Highest polynomial order tried (1–3).
    #[arg(long, default_value_t = 3)]
    pub max_order: usize,
    /// Fixed order for every parameter instead of a selection.
    #[arg(long, conflicts_with = "max_order")]
    pub order: Option<usize>,
    /// Choose the order by leave-one-temperature-out cross-validation instead of BIC.
    #[arg(long)]
    pub leave_one_out: bool,
    /// Write the re-fitted set here (JSON); stdout otherwise.
    #[arg(long)]
    pub output: Option<PathBuf>,
}

/// Re-fits every model of the set in `args.input` from its points.
pub fn fit_thermal_file(args: &FitThermalArgs) -> anyhow::Result<ExitCode> {
    let text = std::fs::read_to_string(&args.input)
        .with_context(|| format!("reading {}", args.input.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not JSON", args.input.display()))?;
    // Either a thermal set, or a coefficients view carrying one.
    let json = match json.get("thermal") {
        Some(inner) if !inner.is_null() => inner.clone(),
        _ => json,
    };
    let mut set: ThermalSetView = serde_json::from_value(json)
        .with_context(|| format!("{}: not a thermal set", args.input.display()))?;
    let order = match args.order {
        Some(q) => OrderChoice::Fixed(q),
        None => OrderChoice::Select {
            max_order: args.max_order,
            criterion: if args.leave_one_out {
                Criterion::LeaveOneTemperatureOut
            } else {
                Criterion::Bic
            },
        },
    };
    let t0_c = set.t0_c;
    for (what, group) in [
        ("accelerometer", &mut set.accelerometer),
        ("gyro", &mut set.gyro),
        ("channels", &mut set.channels),
    ] {
        refit(group, t0_c, order)
            .with_context(|| format!("{}: re-fitting the {what} model", args.input.display()))?;
    }
    let out = serde_json::to_string_pretty(&set)?;
    match &args.output {
        Some(path) => {
            std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))?
        }
        None => println!("{out}"),
    }
    Ok(ExitCode::SUCCESS)
}

fn refit(group: &mut ThermalGroupView, t0_c: f64, order: OrderChoice) -> anyhow::Result<()> {
    let cfg = ThermalFitConfig {
        t0_c,
        order,
        parameters: group
            .model
            .parameters
            .iter()
            .map(|p| ParameterName {
                name: p.name.clone(),
                unit: p.unit.clone(),
            })
            .collect(),
        margin_c: group.model.margin_c,
    };
    let mut model = fit_thermal(&group.points, &cfg)?;
    group.held_out = verify_held_out(&model, &group.points)?;
    // The error common to every point is not in the points: keep the stored one.
    if let Some(shared) = group.model.shared_covariance.take() {
        model = model.with_shared_covariance(shared)?;
    }
    group.model = model;
    Ok(())
}
