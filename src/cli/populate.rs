//! `strapcal dev populate`: a production-size database on demand, for the HTTP benchmark.
//!
//! Two real calibrations of the simulated block SIM-0000000 run in-process first (a channel
//! run and a `full` run, on a quick configuration, through the station's own run functions as
//! `calibrate --mock` does); [`Store::populate_from_templates`] then copies their rows for
//! the requested devices. Progress (devices/s) and the final row counts go to stderr.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail, ensure};
use strapcal_drivers::mock::{BlockSpec, Pacing};
use strapcal_drivers::rig::Rig;

use super::{PopulateArgs, parse_serial};
use crate::config::{Config, StationConfig};
use crate::selector::{MockTransport, RigChoice, seed_for_serial};
use crate::station::{self, NoProgress, Procedure, RunContext, boards};
use crate::storage::{
    MAX_POPULATED_DEVICES, PopulateProgress, PopulateSpec, RunStatus, Store, populated_serial,
};

/// Serial of the simulated block whose real runs are the templates.
const TEMPLATE_INDEX: u64 = 0;

/// Runs `strapcal dev populate`.
pub async fn run(args: &PopulateArgs) -> anyhow::Result<ExitCode> {
    ensure!(args.devices >= 1, "--devices must be at least 1");
    ensure!(
        args.runs_per_device.is_finite() && args.runs_per_device >= 1.0,
        "--runs-per-device must be a number ≥ 1 (got {})",
        args.runs_per_device
    );
    ensure!(args.batch >= 1, "--batch must be at least 1");
    let store = Store::open(&args.db).await?;
    let existing = store.device_count().await?;
    if existing > 0 && !args.append {
        bail!(
            "{} already has {existing} device(s): pass --append to add to it, or give a new file",
            args.db.display()
        );
    }
    let first_index = store.last_populated_index().await? + 1;
    let last_index = first_index + args.devices - 1;
    ensure!(
        last_index <= MAX_POPULATED_DEVICES,
        "serials would run past {} (the last is SIM-{MAX_POPULATED_DEVICES})",
        populated_serial(last_index)
    );

    let started = Instant::now();
    let config = template_config()?;
    let channel_template = template_run(&store, &config, Procedure::Channels).await?;
    let full_template = template_run(&store, &config, Procedure::Full).await?;
    eprintln!(
        "strapcal: template runs {channel_template} (channels) and {full_template} (full) of \
         {} stored in {:.1} s; copying them for {} … {}",
        populated_serial(TEMPLATE_INDEX),
        started.elapsed().as_secs_f64(),
        populated_serial(first_index),
        populated_serial(last_index),
    );

    let spec = PopulateSpec {
        first_index,
        devices: args.devices,
        runs_per_device: args.runs_per_device,
        full_every: args.full_every,
        seed: args.seed,
        batch_devices: args.batch,
        channel_template,
        full_template: Some(full_template),
    };
    let copying = Instant::now();
    let mut last_report = Instant::now();
    store
        .populate_from_templates(&spec, |p: PopulateProgress| {
            if p.done == p.total || last_report.elapsed().as_secs_f64() >= 2.0 {
                last_report = Instant::now();
                let seconds = copying.elapsed().as_secs_f64();
                eprintln!(
                    "strapcal: {} / {} devices ({:.1} %), {:.0} devices/s, {:.0} s",
                    p.done,
                    p.total,
                    100.0 * p.done as f64 / p.total as f64,
                    p.done as f64 / seconds.max(1e-9),
                    seconds
                );
            }
        })
        .await
        .context("copying the template runs")?;
    let seconds = started.elapsed().as_secs_f64();
    eprintln!(
        "strapcal: populated {} in {seconds:.1} s",
        args.db.display()
    );
    for (table, count) in store.table_counts().await? {
        eprintln!("  {table:<22} {count:>12}");
    }
    store.close().await;
    let bytes = std::fs::metadata(&args.db)
        .with_context(|| format!("reading the size of {}", args.db.display()))?
        .len();
    eprintln!("  {:<22} {:>12.1} MB", "file size", bytes as f64 / 1e6);
    Ok(ExitCode::SUCCESS)
}

/// A quick configuration well inside the physics (3 channel stages, 1 s dwells): the
/// templates take about a second.
fn template_config() -> anyhow::Result<Config> {
    let mut station = StationConfig::default();
    station.channels.stages = 3;
    station.channels.pilot_cycles = 5;
    station.channels.target_offset_u_v = 1e-6;
    station.channels.min_cycles = 5;
    station.channels.max_cycles = 40;
    station.sensors.dwell_s = 1.0;
    Config::from_station(station)
}

/// Runs `procedure` on the simulated block SIM-0000000 (direct transport, simulated rig) into
/// `store`; returns the run id, which must have passed.
async fn template_run(store: &Store, config: &Config, procedure: Procedure) -> anyhow::Result<i64> {
    let serial = parse_serial(&populated_serial(TEMPLATE_INDEX))?;
    let spec = BlockSpec::random(seed_for_serial(&serial), serial);
    let mut opened = boards::open_mock_with_rig(
        spec,
        MockTransport::Direct,
        config,
        Pacing::Simulated,
        &RigChoice::Sim,
    )
    .await
    .context("opening the simulated block")?;
    let run = RunContext {
        procedure,
        ..RunContext::default()
    };
    let report = station::calibrate_with_rig(
        opened.board.as_mut(),
        opened.rig.as_deref_mut().map(|r| r as &mut dyn Rig),
        config,
        store,
        &run,
        &NoProgress,
    )
    .await
    .with_context(|| format!("template run ({})", procedure.as_str()))?;
    match (report.status, report.run_id) {
        (RunStatus::Passed, Some(id)) => Ok(id),
        (status, _) => bail!(
            "the template run ({}) did not pass: {} {}",
            procedure.as_str(),
            status.as_str(),
            report.reason.unwrap_or_default()
        ),
    }
}
