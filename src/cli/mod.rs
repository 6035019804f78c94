//! The command line (clap): parsed flags become a validated [`Config`] and board selectors;
//! orchestration never sees raw strings.
//!
//! The room of the command line: the flags ([`args`]), this dispatcher, `strapcal fit`
//! ([`fit`]), `strapcal allan` ([`allan`]), `strapcal noise` ([`noise`]), `strapcal user` / `strapcal token`
//! ([`users`]) and `strapcal dev populate` (`populate.rs`).

pub mod allan;
mod args;
pub mod fit;
mod mock_board;
pub mod noise;
pub mod nvm;
mod populate;
pub mod thermal;
pub mod users;

pub use args::*;

use std::net::SocketAddr;
use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, bail};
use clap::Parser;
use strapcal_drivers::SerialNumber;
use strapcal_drivers::mock::Pacing;

use crate::config::Config;
use crate::report;
use crate::selector::{BoardSelector, ChamberChoice, MockSource, RigChoice, seed_for_serial};
use crate::station::{self, NoProgress, Progress, RunContext, boards};
use crate::storage::{RunStatus, Store};

/// Parses the command line and runs it.
pub fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_new(&cli.log).context("--log filter")?)
        .with_writer(std::io::stderr)
        .with_ansi(report::stderr_colors())
        .init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(dispatch(cli.command))
}

fn parse_serial(text: &str) -> anyhow::Result<SerialNumber> {
    SerialNumber::parse(text).with_context(|| format!("serial number {text:?}"))
}

async fn dispatch(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Calibrate(args) => calibrate(args).await,
        Command::Coefficients { serial, db, format } => {
            let serial = parse_serial(&serial)?;
            let store = open_existing(&db).await?;
            match store.current_coefficients(&serial).await? {
                Some(view) => {
                    match format {
                        Format::Json => println!("{}", serde_json::to_string_pretty(&view)?),
                        Format::Table => print!("{}", report::coefficients_table(&view)),
                    }
                    Ok(ExitCode::SUCCESS)
                }
                None if store.device_exists(&serial).await? => {
                    eprintln!(
                        "error: block {serial} has no current coefficient set (no run has passed) in {}",
                        db.display()
                    );
                    Ok(ExitCode::from(1))
                }
                None => {
                    eprintln!("error: no block with serial {serial} in {}", db.display());
                    Ok(ExitCode::from(1))
                }
            }
        }
        Command::Compensate {
            serial,
            temperature,
            db,
            format,
        } => {
            let serial = parse_serial(&serial)?;
            let store = open_existing(&db).await?;
            crate::cli::thermal::compensate(&store, &serial, temperature, format, &db).await
        }
        Command::History { serial, db, format } => {
            let serial = parse_serial(&serial)?;
            let store = open_existing(&db).await?;
            // The history never shows a run of a dead station as running.
            interrupt_dead_runs(&store).await?;
            if !store.device_exists(&serial).await? {
                eprintln!("error: no block with serial {serial} in {}", db.display());
                return Ok(ExitCode::from(1));
            }
            let runs = store.history(&serial).await?;
            match format {
                Format::Json => println!("{}", serde_json::to_string_pretty(&runs)?),
                Format::Table => print!("{}", report::history_table(&runs)),
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Serve {
            db,
            listen,
            config,
            terminal_prompts,
        } => {
            let station = config.as_deref().map(Config::load).transpose()?;
            let http = station
                .as_ref()
                .map_or_else(crate::config::HttpConfig::default, |c| {
                    c.station.http.clone()
                });
            // The panel's configurations: the station's file first (the default), then the
            // built-in one.
            let mut configs = Vec::new();
            if let Some(station) = station {
                configs.push(("station".to_owned(), station));
            }
            configs.push(("default".to_owned(), Config::default()));
            let panel = crate::panel::PanelSettings {
                configs,
                terminal_prompts,
            };
            let store = Store::open_with_readers(&db, http.read_connections).await?;
            refuse_open_station(&store, listen, &db).await?;
            interrupt_dead_runs(&store).await?;
            let listener = tokio::net::TcpListener::bind(listen)
                .await
                .with_context(|| format!("listening on {listen}"))?;
            eprintln!(
                "strapcal: serving {} on http://{}",
                db.display(),
                listener.local_addr()?
            );
            let shutdown = tokio_util::sync::CancellationToken::new();
            let on_signal = shutdown.clone();
            // SIGINT or SIGTERM: stop accepting, abort the panel's runs (stored `aborted`),
            // finish what is in flight.
            let mut terminate =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
            tokio::spawn(async move {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = terminate.recv() => {}
                }
                on_signal.cancel();
            });
            // Runs of stations that die while this server runs: marked as their leases expire.
            let _sweeper = tokio_util::task::AbortOnDropHandle::new(tokio::spawn(sweep_dead_runs(
                store.clone(),
                SWEEP_INTERVAL,
            )));
            // The dummy password hash, computed before the first login needs it.
            tokio::task::spawn_blocking(crate::auth::warm_up);
            let state = crate::http::AppState::with_config(store, http)
                .with_panel(panel)
                .listening_on(listener.local_addr()?);
            crate::http::serve(listener, state, shutdown).await?;
            Ok(ExitCode::SUCCESS)
        }
        Command::User { what } => crate::cli::users::user(what).await,
        Command::Token { what } => crate::cli::users::token(what).await,
        Command::MockBoard {
            pty: _,
            can_slcan_pty,
            node_id,
            serial,
            block,
            seed,
            realtime,
            already_streaming,
            config,
        } => {
            let source = match block {
                Some(path) => MockSource::Block(path),
                None => {
                    let serial = parse_serial(serial.as_deref().unwrap_or("SIM-0001"))?;
                    MockSource::Seed {
                        seed: seed.unwrap_or_else(|| seed_for_serial(&serial)),
                        serial,
                    }
                }
            };
            let mut spec = boards::mock_spec(&source)?;
            spec.faults.already_streaming |= already_streaming;
            let config = match &config {
                Some(path) => Config::load(path)?,
                None => Config::default(),
            };
            let pacing = if realtime {
                Pacing::RealTime
            } else {
                Pacing::Simulated
            };
            let node = can_slcan_pty.then_some(node_id);
            crate::cli::mock_board::serve(spec, &config, pacing, node).await
        }
        Command::Noise(args) => {
            let store = open_existing(&args.db).await?;
            crate::cli::noise::run(&store, &args, &args.db).await
        }
        Command::Export {
            run_id,
            samples,
            curve,
            db,
        } => {
            let store = open_existing(&db).await?;
            if let Some(path) = &curve {
                crate::cli::allan::export_curve(&store, run_id, path, &db).await?;
            }
            match &samples {
                Some(path) => crate::cli::fit::export_samples(&store, run_id, path, &db).await,
                None => Ok(ExitCode::SUCCESS),
            }
        }
        Command::Allan {
            no_header,
            input,
            rate,
            column,
            unit,
            format,
        } => crate::cli::allan::run(
            &input,
            &crate::cli::allan::AllanInput {
                rate_hz: rate,
                column: column.as_deref(),
                unit: &unit,
                no_header,
            },
            format == AllanFormat::Json,
        ),
        Command::Fit { what } => crate::cli::fit::run(what),
        Command::Nvm(args) => crate::cli::nvm::run(args).await,
        Command::Dev {
            what: DevCommand::Populate(args),
        } => populate::run(&args).await,
        Command::DefaultConfig => {
            print!("{}", Config::default().toml);
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `strapcal serve` on a non-loopback address: refused while the database has no user and no
/// live token (nobody could log in, and anonymous reads are off there); warned otherwise.
async fn refuse_open_station(store: &Store, listen: SocketAddr, db: &Path) -> anyhow::Result<()> {
    if listen.ip().is_loopback() {
        return Ok(());
    }
    if !store.has_credentials().await? {
        bail!(
            "refusing to serve on the non-loopback address {listen}: {} has no user and no API              token, so nobody could log in. Either add a user with `strapcal user add NAME              --role viewer|operator|engineer --password-stdin --db {}` (or a token with              `strapcal token create`), or listen on loopback (`--listen 127.0.0.1:8080`) and              put the station behind a reverse proxy on 127.0.0.1",
            db.display(),
            db.display()
        );
    }
    tracing::warn!(
        %listen,
        "serving on a non-loopback address: reachable from the network; anonymous reads are          off unless [http] anonymous_read = true"
    );
    Ok(())
}

/// How often `strapcal serve` looks for runs whose lease expired.
const SWEEP_INTERVAL: std::time::Duration = std::time::Duration::from_secs(2);

/// Marks the runs of dead stations (lease expired) `interrupted` and says so on stderr.
async fn interrupt_dead_runs(store: &Store) -> anyhow::Result<()> {
    for run in store.interrupt_expired_runs().await? {
        eprintln!(
            "strapcal: run {} of {} marked interrupted: {}",
            run.run_id, run.serial, run.reason
        );
    }
    Ok(())
}

/// Repeats [`interrupt_dead_runs`] every `interval` (errors are logged, not fatal).
async fn sweep_dead_runs(store: Store, interval: std::time::Duration) {
    let mut ticks = tokio::time::interval(interval);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    ticks.tick().await;
    loop {
        ticks.tick().await;
        if let Err(e) = interrupt_dead_runs(&store).await {
            tracing::warn!("looking for runs of dead stations: {e:#}");
        }
    }
}

/// SIGINT and SIGTERM handling of `strapcal calibrate`: the first signal cancels `cancel`
/// (reason "interrupted by SIGINT" / "… SIGTERM"), a second one exits at once with the
/// signal's exit code. Returns the exit code the first signal asks for, once it arrives.
async fn watch_signals(cancel: station::Cancel) -> anyhow::Result<impl Future<Output = u8>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut sigint = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    let mut sigterm = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    let (first_tx, first_rx) = tokio::sync::oneshot::channel::<u8>();
    tokio::spawn(async move {
        let mut first_tx = Some(first_tx);
        loop {
            let (name, code) = tokio::select! {
                _ = sigint.recv() => ("SIGINT", EXIT_SIGINT),
                _ = sigterm.recv() => ("SIGTERM", EXIT_SIGTERM),
            };
            match first_tx.take() {
                Some(tx) => {
                    eprintln!(
                        "strapcal: {name}: aborting the running calibrations (stopping the \
                         streams, restoring the inputs; {name} again exits at once)"
                    );
                    cancel.cancel(format!("interrupted by {name}"));
                    let _ = tx.send(code);
                }
                None => {
                    eprintln!("strapcal: second signal ({name}): exiting now");
                    std::process::exit(i32::from(code));
                }
            }
        }
    });
    Ok(async move { first_rx.await.unwrap_or(1) })
}

/// Exit code after SIGINT (128 + 2), as shells report it.
const EXIT_SIGINT: u8 = 130;
/// Exit code after SIGTERM (128 + 15).
const EXIT_SIGTERM: u8 = 143;

async fn open_existing(db: &Path) -> anyhow::Result<Store> {
    if !db.exists() {
        bail!(
            "database {} does not exist (run `strapcal calibrate` first, or pass --db)",
            db.display()
        );
    }
    Ok(Store::open(db).await?)
}

fn selectors(args: &CalibrateArgs, config: &Config) -> anyhow::Result<Vec<BoardSelector>> {
    if args.mock {
        let transport = args.mock_transport;
        if let Some(path) = &args.block {
            return Ok(vec![BoardSelector::Mock {
                source: MockSource::Block(path.clone()),
                transport,
            }]);
        }
        if args.count == 0 {
            bail!("--count must be at least 1");
        }
        if args.count > 1 {
            return (1..=args.count)
                .map(|i| {
                    let serial = parse_serial(&format!("SIM-{i:04}"))?;
                    let seed = args
                        .seed
                        .map_or_else(|| seed_for_serial(&serial), |s| s + i as u64);
                    Ok(BoardSelector::Mock {
                        source: MockSource::Seed { seed, serial },
                        transport,
                    })
                })
                .collect();
        }
        let serial = parse_serial(args.serial.as_deref().unwrap_or("SIM-0001"))?;
        let seed = args.seed.unwrap_or_else(|| seed_for_serial(&serial));
        return Ok(vec![BoardSelector::Mock {
            source: MockSource::Seed { seed, serial },
            transport,
        }]);
    }
    if let Some(path) = &args.port {
        return Ok(vec![BoardSelector::Serial {
            path: path.clone(),
            baud: args.baud,
        }]);
    }
    if let Some(bus) = &args.can {
        let selector = match args.node_id {
            Some(node) => format!("can:{bus},node={node}"),
            None => format!("can:{bus}"),
        };
        return Ok(vec![
            BoardSelector::parse(&selector).with_context(|| format!("--can {bus}"))?,
        ]);
    }
    if config.boards.is_empty() {
        bail!(
            "no board to calibrate: give --mock, --port PATH, --can BUS, or boards in the --config file"
        );
    }
    Ok(config.boards.clone())
}

async fn calibrate(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    let selectors = selectors(&args, &config)?;
    let cancel = station::Cancel::new();
    let signalled = watch_signals(cancel.clone()).await?;
    let store = Store::open(&args.db).await?;
    interrupt_dead_runs(&store).await?;
    let run = RunContext {
        operator: args
            .operator
            .clone()
            .unwrap_or_else(|| config.station.operator.clone()),
        procedure: match args.procedure {
            ProcedureArg::Channels => station::Procedure::Channels,
            ProcedureArg::Noise => station::Procedure::Noise,
            ProcedureArg::Accel => station::Procedure::Accel,
            ProcedureArg::Gyro => station::Procedure::Gyro,
            ProcedureArg::Full => station::Procedure::Full,
            ProcedureArg::Thermal => station::Procedure::Thermal,
            ProcedureArg::Acceptance => station::Procedure::Acceptance,
        },
        cancel: cancel.clone(),
        // A simulated block starts with an empty NVM: flash it, as a production line does.
        flash_model: args.mock && args.procedure == ProcedureArg::Acceptance,
        ..RunContext::default()
    };
    let mut opened = Vec::new();
    let pacing = if args.realtime {
        Pacing::RealTime
    } else {
        Pacing::Simulated
    };
    let real_rig = matches!(args.rig, RigChoice::Prompt | RigChoice::Serial { .. });
    if real_rig && selectors.len() > 1 {
        bail!(
            "--rig {} moves one block: calibrate one board at a time with it",
            args.rig
        );
    }
    let real_chamber = matches!(
        args.chamber,
        ChamberChoice::Prompt | ChamberChoice::Serial { .. }
    );
    if real_chamber && selectors.len() > 1 {
        bail!(
            "--chamber {} is opened per block: calibrate one board at a time with it",
            args.chamber
        );
    }
    for selector in &selectors {
        let board =
            boards::open_with_fixtures(selector, &config, pacing, &args.rig, &args.chamber).await;
        opened.push(board.with_context(|| format!("opening board {selector}"))?);
    }
    let bars = (!args.quiet).then(report::Bars::new);
    let reports = station::calibrate_all(opened, &config, &store, &run, |i| -> Arc<dyn Progress> {
        match &bars {
            Some(bars) => Arc::new(bars.bar(i, &selectors[i].to_string())),
            None => Arc::new(NoProgress),
        }
    })
    .await?;
    print!("{}", report::summary(&reports, &args.db));
    if run.procedure == station::Procedure::Noise {
        let passed: Vec<i64> = reports
            .iter()
            .filter(|(r, _)| r.status == RunStatus::Passed)
            .filter_map(|(r, _)| r.run_id)
            .collect();
        crate::cli::noise::print_runs(&store, &passed, &args.db).await?;
    }
    if let Some(path) = &args.truth_out {
        let rows = report::truth_rows(&reports, config.station.sensors.g_unit_mps2);
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if cancel.is_cancelled() {
        return Ok(ExitCode::from(signalled.await));
    }
    let all_passed = reports.iter().all(|(r, _)| r.status == RunStatus::Passed);
    Ok(if all_passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
