//! Part 1: disconnects injected at random points, across transports and procedures.
//!
//! Every run is a pair on a fresh simulated block (new device, empty NVM) of one seeded
//! description: a clean probe run, which must pass and becomes current, and then the faulted
//! run on a fresh device of the same description, with the disconnect placed uniformly
//! within what the probe measured (samples the station read, requests it made, bytes it read
//! or CAN frames on the bus until its last request — always after IDENTIFY, so a run is
//! begun). The simulation is
//! deterministic for one description, so a point inside the probe's span strikes inside the
//! faulted run. Both go into one SQLite file, audited at the end.
//!
//! Injections per transport (all cut the link; the error comes from the real transport code):
//!
//! | transport | injections |
//! |---|---|
//! | `direct` (`SimBoard`) | unplug after sample k |
//! | `in-process` (protocol v1 on a pipe) | unplug after sample k; the stream ends after byte k |
//! | `pty` (the real serial path) | unplug after sample k; the pty server dropped before request k |
//! | `can-sim` (`SimBus`) | unplug after sample k (the node leaves the bus); bus-off after frame k |
//! | `can-slcan` (slcan on a pty) | unplug after sample k; the adapter dropped before request k |

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use strapcal::config::Config;
use strapcal::station::boards::mock_site;
use strapcal::station::{NoProgress, Procedure, RunContext, RunReport, calibrate_with_rig};
use strapcal::storage::{RunStatus, Store};
use strapcal_drivers::can::{CanBoard, SimBus, SimFault, open_bus};
use strapcal_drivers::mock::canopen_node::serve_canopen;
use strapcal_drivers::mock::{
    self, BlockSpec, Pacing, PtyBoardServer, SimBoard, SimDevice, SlcanBlockServer,
};
use strapcal_drivers::rig::SimRig;
use strapcal_drivers::transport::{StreamBoard, open_serial};
use strapcal_drivers::{Board, SerialNumber};

use super::inject::{BoardCounts, CutStream, FaultBoard, Meter, Plug};

/// Whether an injected fault met the station.
type Struck = Box<dyn Fn() -> bool + Send>;
use super::{PartReport, audit, item_seed};

/// How a simulated block is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Transport {
    /// `SimBoard`, no bytes.
    Direct,
    /// Protocol v1 over an in-process pipe.
    InProcess,
    /// Protocol v1 over a pty through `serialport`.
    Pty,
    /// CANopen on the in-process `SimBus`.
    CanSim,
    /// CANopen behind the simulated slcan adapter on a pty.
    CanSlcan,
}

/// Every transport, in draw order.
pub const TRANSPORTS: [Transport; 5] = [
    Transport::Direct,
    Transport::InProcess,
    Transport::Pty,
    Transport::CanSim,
    Transport::CanSlcan,
];

/// The procedures the part draws from.
pub const PROCEDURES: [Procedure; 3] = [Procedure::Channels, Procedure::Noise, Procedure::Full];

impl Transport {
    /// The name used by `--mock-transport`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Direct => "direct",
            Self::InProcess => "in-process",
            Self::Pty => "pty",
            Self::CanSim => "can-sim",
            Self::CanSlcan => "can-slcan",
        }
    }

    fn kinds(self) -> &'static [Kind] {
        match self {
            Self::Direct => &[Kind::AfterSamples],
            Self::InProcess => &[Kind::AfterSamples, Kind::AfterBytes],
            Self::Pty | Self::CanSlcan => &[Kind::AfterSamples, Kind::BeforeRequest],
            Self::CanSim => &[Kind::AfterSamples, Kind::BusOff],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    AfterSamples,
    BeforeRequest,
    AfterBytes,
    BusOff,
}

/// Where the link is cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Injection {
    /// No fault (the probe).
    None,
    /// The block unplugs after streaming this many samples.
    AfterSamples(u64),
    /// The block's server is dropped just before this request (0 = IDENTIFY).
    BeforeRequest(u64),
    /// The host's stream ends after this many bytes read.
    AfterBytes(u64),
    /// The CAN bus goes bus-off after this many frames.
    BusOff(u64),
}

impl std::fmt::Display for Injection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::None => write!(f, "none"),
            Self::AfterSamples(k) => write!(f, "unplug after sample {k}"),
            Self::BeforeRequest(k) => write!(f, "plug pulled before request {k}"),
            Self::AfterBytes(k) => write!(f, "stream ends after byte {k}"),
            Self::BusOff(k) => write!(f, "bus-off after frame {k}"),
        }
    }
}

/// A connected simulated block: the board (counting), its rig, and the transport's meter.
struct Link {
    board: FaultBoard,
    rig: SimRig,
    meter: Meter,
    struck: Struck,
}

/// Connects a fresh device of `spec` on `transport` with `injection` planned.
async fn connect(
    transport: Transport,
    spec: &BlockSpec,
    injection: Injection,
    config: &Config,
) -> anyhow::Result<Link> {
    let mut spec = spec.clone();
    if let Injection::AfterSamples(k) = injection {
        spec.faults.unplug_after_samples = Some(k);
    }
    let mut device = SimDevice::new(spec);
    let rig = SimRig::new(mock_site(config));
    rig.attach(&mut device);
    let node_id = config.station.can.node_id;
    let zero = || Arc::new(|| 0u64) as Meter;
    let (board, plug, meter, struck): (Box<dyn Board>, Option<Plug>, _, _) = match transport {
        Transport::Direct => (Box::new(SimBoard::new(device)), None, zero(), None),
        Transport::InProcess => {
            let (host, block) = tokio::io::duplex(64 * 1024);
            let serial = device.spec().serial.clone();
            tokio::spawn(mock::firmware::serve(device, block, Pacing::Simulated));
            let cut_after = match injection {
                Injection::AfterBytes(k) => Some(k),
                _ => None,
            };
            let stream = CutStream::new(host, cut_after);
            let (m1, m2) = (stream.meter(), stream.meter());
            let name = format!("mock:in-process ({serial})");
            let board = StreamBoard::new(stream, name, config.link_settings());
            (
                Box::new(board),
                None,
                Arc::new(move || m1.read_bytes()) as Meter,
                Some(Box::new(move || m2.struck()) as Struck),
            )
        }
        Transport::Pty => {
            let server = PtyBoardServer::start(device, Pacing::Simulated)?;
            let board = open_serial(
                server.path(),
                &config.serial_settings(),
                config.link_settings(),
            )?;
            (
                Box::new(board),
                Some(Box::new(server) as Plug),
                zero(),
                None,
            )
        }
        Transport::CanSim => {
            let bus = SimBus::new();
            tokio::spawn(serve_canopen(device, node_id, bus.node("block")));
            let board = CanBoard::connect(bus.node("station"), node_id, config.can_settings())
                .await
                .context("connecting to the simulated CANopen node")?;
            let mut struck = None;
            if let Injection::BusOff(k) = injection {
                bus.inject(SimFault::BusOff { after_frames: k });
                let b = bus.clone();
                struck = Some(Box::new(move || b.frames_sent() >= k) as Struck);
            }
            let frames = Arc::new(move || bus.frames_sent()) as Meter;
            (Box::new(board), None, frames, struck)
        }
        Transport::CanSlcan => {
            let server = SlcanBlockServer::start(device, node_id)?;
            let bitrate = config.station.can.bitrate;
            let link = open_bus(&format!("slcan:{}@{bitrate}", server.path())).await?;
            let board = CanBoard::connect(link, node_id, config.can_settings())
                .await
                .context("connecting through the simulated slcan adapter")?;
            (
                Box::new(board),
                Some(Box::new(server) as Plug),
                zero(),
                None,
            )
        }
    };
    let mut board = FaultBoard::new(board, plug);
    if let Injection::BeforeRequest(k) = injection {
        board = board.pull_before_request(k);
    }
    // Samples and pulled plugs strike by construction (see the module docs); the byte cut
    // and bus-off say themselves whether the station met them.
    let struck = struck.unwrap_or_else(|| Box::new(|| true));
    Ok(Link {
        board,
        rig,
        meter,
        struck,
    })
}

/// One run's outcome and what its link counted.
struct Outcome {
    report: RunReport,
    counts: BoardCounts,
    struck: bool,
}

async fn run_once(
    transport: Transport,
    spec: &BlockSpec,
    injection: Injection,
    procedure: Procedure,
    config: &Config,
    store: &Store,
) -> anyhow::Result<Outcome> {
    let Link {
        board,
        mut rig,
        meter,
        struck,
    } = connect(transport, spec, injection, config).await?;
    let mut board = board.with_meter(meter);
    let run = RunContext {
        operator: "fault-campaign".into(),
        procedure,
        ..RunContext::default()
    };
    let report = calibrate_with_rig(&mut board, Some(&mut rig), config, store, &run, &NoProgress)
        .await
        .context("storage failed during a campaign run")?;
    let counts = board.counts();
    let struck = match injection {
        Injection::None => false,
        Injection::BeforeRequest(_) => counts.pulled,
        _ => struck(),
    };
    Ok(Outcome {
        report,
        counts,
        struck,
    })
}

/// The faulted run's verdict.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Verdict {
    /// Aborted or failed, reason names the disconnect, the probe's set still current.
    Ok,
    /// The disconnect fell after the last thing the run needed; the run passed.
    NotStruck,
    /// Anything else, described.
    Bad(String),
}

/// Options of the disconnect part.
#[derive(Debug, Clone)]
pub struct DisconnectOptions {
    /// Faulted runs (each after its probe).
    pub runs: usize,
    /// Seed of every choice.
    pub seed: u64,
    /// The transports drawn from (all of [`TRANSPORTS`] for the campaign).
    pub transports: Vec<Transport>,
}

fn pick<T: Copy>(rng: &mut StdRng, items: &[T]) -> T {
    items[rng.random_range(0..items.len())]
}

/// Point `k` uniform in `[lo, hi)` (`lo` when the span is empty).
fn point(rng: &mut StdRng, lo: u64, hi: u64) -> u64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// Runs the part into the SQLite file at `db` and audits it.
pub async fn run(options: &DisconnectOptions, db: &Path) -> anyhow::Result<PartReport> {
    anyhow::ensure!(!options.transports.is_empty(), "no transport to draw from");
    let config = super::campaign_config()?;
    let store = Store::open(db).await?;
    let mut report = PartReport::new(format!(
        "disconnects: {} runs, seed {}",
        options.runs, options.seed
    ));
    let mut table: BTreeMap<(Transport, &'static str), [u64; 4]> = BTreeMap::new();
    let mut bad = Vec::new();
    let mut not_struck = Vec::new();
    let mut probes_failed = Vec::new();
    let mut by_status: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut by_cause: BTreeMap<&'static str, u64> = BTreeMap::new();
    for i in 0..options.runs {
        let mut rng = StdRng::seed_from_u64(item_seed(options.seed, 1, i as u64));
        let transport = pick(&mut rng, &options.transports);
        let procedure = pick(&mut rng, &PROCEDURES);
        let kind = pick(&mut rng, transport.kinds());
        let serial = SerialNumber::parse(&format!("DC-{i:04}"))?;
        let spec = BlockSpec::random(rng.random(), serial.clone());
        let probe = run_once(
            transport,
            &spec,
            Injection::None,
            procedure,
            &config,
            &store,
        )
        .await?;
        if probe.report.status != RunStatus::Passed {
            probes_failed.push(format!("{serial}: {:?}", probe.report.reason));
        }
        let c = probe.counts;
        let injection = match kind {
            Kind::AfterSamples => Injection::AfterSamples(point(&mut rng, 1, c.samples)),
            Kind::BeforeRequest => Injection::BeforeRequest(point(&mut rng, 1, c.requests)),
            // Before the last request: its answer still has to cross the link.
            Kind::AfterBytes => Injection::AfterBytes(point(
                &mut rng,
                c.meter_at_identify,
                c.meter_at_last_request,
            )),
            Kind::BusOff => Injection::BusOff(point(
                &mut rng,
                c.meter_at_identify,
                c.meter_at_last_request,
            )),
        };
        let faulted = run_once(transport, &spec, injection, procedure, &config, &store).await?;
        let current = store.current_coefficients(&serial).await?.map(|v| v.run_id);
        let verdict = judge(&probe, &faulted, current, procedure);
        *by_status.entry(faulted.report.status.as_str()).or_default() += 1;
        if faulted.report.status != RunStatus::Passed {
            let reason = faulted.report.reason.as_deref().unwrap_or_default();
            *by_cause.entry(cause(reason)).or_default() += 1;
        }
        let row = table
            .entry((transport, procedure.as_str()))
            .or_insert([0; 4]);
        row[0] += 1;
        match &verdict {
            Verdict::Ok => row[1] += 1,
            Verdict::NotStruck => {
                row[2] += 1;
                not_struck.push(format!(
                    "run {i} ({serial}, {}, {}, {injection})",
                    transport.name(),
                    procedure.as_str()
                ));
            }
            Verdict::Bad(why) => {
                row[3] += 1;
                bad.push(format!(
                    "run {i} ({serial}, {}, {}, {injection}): {why}",
                    transport.name(),
                    procedure.as_str()
                ));
            }
        }
    }
    store.close().await;
    report.figure(
        "faulted runs by status",
        by_status
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    report.figure(
        "reasons of the runs that did not pass",
        by_cause
            .iter()
            .map(|(s, n)| format!("{s} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
    );
    for ((transport, procedure), [n, ok, not_struck, bad]) in &table {
        report.figure(
            format!("{} / {procedure}", transport.name()),
            format!(
                "{n} runs: {ok} aborted naming the disconnect, {not_struck} not struck, {bad} bad"
            ),
        );
    }
    if !not_struck.is_empty() {
        report.figure(
            "not struck (the cut fell after the last read the run needed; it passed)",
            not_struck.join("; "),
        );
    }
    report.check(
        "probe runs passed",
        probes_failed.is_empty(),
        if probes_failed.is_empty() {
            format!("{} of {}", options.runs, options.runs)
        } else {
            probes_failed.join("; ")
        },
    );
    report.check(
        "faulted runs aborted/failed with a reason naming the disconnect, previous set kept",
        bad.is_empty(),
        if bad.is_empty() {
            "every struck run".to_owned()
        } else {
            format!("{} bad: {}", bad.len(), bad.join("; "))
        },
    );
    audit::audit(db).await?.report_into(&mut report);
    Ok(report)
}

/// A short name for what a reason says went wrong, for the table.
fn cause(reason: &str) -> &'static str {
    const CAUSES: [(&str, &str); 6] = [
        ("bus-off", "CAN bus-off"),
        ("no heartbeat", "CAN heartbeat lost"),
        ("closed the link", "end of stream"),
        ("the fault campaign cut the link", "write refused (cut)"),
        ("was unplugged", "SimBoard unplugged"),
        ("disconnected", "other disconnect"),
    ];
    CAUSES
        .iter()
        .find(|(needle, _)| reason.contains(needle))
        .map_or("not a disconnect", |(_, name)| name)
}

fn judge(
    probe: &Outcome,
    faulted: &Outcome,
    current: Option<i64>,
    procedure: Procedure,
) -> Verdict {
    let r = &faulted.report;
    if r.status == RunStatus::Passed {
        return if faulted.struck {
            Verdict::Bad("passed although the disconnect struck".into())
        } else {
            Verdict::NotStruck
        };
    }
    if r.run_id.is_none() {
        return Verdict::Bad(format!("no run was stored: {:?}", r.reason));
    }
    let reason = r.reason.clone().unwrap_or_default();
    let lower = reason.to_lowercase();
    if !(lower.contains("disconnected") || lower.contains("bus-off")) {
        return Verdict::Bad(format!(
            "{}: reason does not name the disconnect: {reason:?}",
            r.status.as_str()
        ));
    }
    if !matches!(r.status, RunStatus::Aborted | RunStatus::Failed) {
        return Verdict::Bad(format!("status {}", r.status.as_str()));
    }
    let expected = match (procedure, probe.report.status) {
        (Procedure::Noise, _) => None,
        (_, RunStatus::Passed) => probe.report.run_id,
        _ => None,
    };
    if current != expected {
        return Verdict::Bad(format!(
            "current channel set from run {current:?}, expected the probe's {expected:?}"
        ));
    }
    Verdict::Ok
}
