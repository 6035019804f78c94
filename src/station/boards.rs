//! Opening the board a [`BoardSelector`] names — a serial port, a CAN bus, or a simulated
//! block on the transport it asks for — the rig a [`RigChoice`] names and the chamber a
//! [`ChamberChoice`] names (`super::chambers`).

use anyhow::Context;
use strapcal_drivers::Board;
use strapcal_drivers::can::{CanBoard, open_bus};
use strapcal_drivers::mock::{
    self, BlockSpec, PtyBoardServer, SimBoard, SimDevice, SlcanBlockServer,
};
use strapcal_drivers::transport::open_serial;

use strapcal_drivers::mock::{MotionSite, PtyPositionerServer, SimPositioner};
use strapcal_drivers::rig::{PromptRig, Rig, SerialRigSettings, SimRig, Tandem, open_serial_rig};

use crate::config::Config;
use crate::selector::{BoardSelector, ChamberChoice, MockSource, MockTransport, RigChoice};
use strapcal_drivers::chamber::Chamber;

/// Whatever serves a simulated block (a pty server, an slcan adapter); dropping it stops it.
pub type KeepAlive = Box<dyn Send>;

/// An open board, and what keeps a simulated one alive.
pub struct OpenedBoard {
    /// The board.
    pub board: Box<dyn Board>,
    /// What moves the block for the sensor procedures, if anything.
    pub rig: Option<Box<dyn Rig>>,
    /// What holds it at temperature for procedure `thermal`, if anything.
    pub chamber: Option<Box<dyn Chamber>>,
    /// For a simulated block, its description (the truth behind the estimates).
    pub truth: Option<BlockSpec>,
    /// For a simulated block on a pty, its servers (stop when dropped).
    pub server: Option<KeepAlive>,
}

/// The rig `choice` names for a real board (`None`: no rig).
pub async fn open_rig(choice: &RigChoice) -> anyhow::Result<Option<Box<dyn Rig>>> {
    Ok(match choice {
        RigChoice::Auto => None,
        RigChoice::Prompt => Some(Box::new(PromptRig::stdio())),
        RigChoice::Serial { path, baud } => {
            let mut settings = SerialRigSettings::default();
            if let Some(baud) = baud {
                settings.baud = *baud;
            }
            Some(Box::new(
                open_serial_rig(path, &settings)
                    .await
                    .with_context(|| format!("opening the rig on {path}"))?,
            ))
        }
        RigChoice::Sim | RigChoice::SimPositioner => {
            anyhow::bail!("--rig {choice} moves only a simulated block (mock:...)")
        }
    })
}

/// The world a simulated block is in: the station's latitude and local gravity, so that the
/// fits' reference gravity is the gravity the simulated sensors feel.
pub fn mock_site(config: &Config) -> MotionSite {
    let s = &config.station.sensors;
    MotionSite {
        latitude_deg: s.latitude_deg,
        local_g_mps2: s.gravity(),
    }
}

/// What moves a simulated block: a `--rig` choice, or a rig the simulated block follows
/// (the browser panel's prompts).
enum MockRig<'a> {
    Choice(&'a RigChoice),
    Lead(Box<dyn Rig>),
}

/// Attaches the rig `choice` names to the simulated `device`; a pty server it needs is
/// returned to be kept alive.
async fn mock_rig(
    choice: MockRig<'_>,
    device: &mut SimDevice,
    config: &Config,
) -> anyhow::Result<(Box<dyn Rig>, Option<KeepAlive>)> {
    let sim = SimRig::new(mock_site(config));
    sim.attach(device);
    let choice = match choice {
        MockRig::Lead(lead) => return Ok((Box::new(Tandem::new(lead, sim)), None)),
        MockRig::Choice(choice) => choice,
    };
    Ok(match choice {
        RigChoice::Auto | RigChoice::Sim => (Box::new(sim), None),
        RigChoice::Prompt => (Box::new(Tandem::new(PromptRig::stdio(), sim)), None),
        RigChoice::SimPositioner => {
            let positioner = SimPositioner::new().drive(sim.handle().clone(), sim.site());
            let server = PtyPositionerServer::start(positioner)?;
            let rig = open_serial_rig(server.path(), &SerialRigSettings::default()).await?;
            (Box::new(rig), Some(Box::new(server) as KeepAlive))
        }
        RigChoice::Serial { .. } => {
            anyhow::bail!(
                "a simulated block cannot be moved by a real positioner (--rig {choice}); use sim-positioner"
            )
        }
    })
}

/// The block description a mock selector names.
pub fn mock_spec(source: &MockSource) -> anyhow::Result<BlockSpec> {
    match source {
        MockSource::Seed { seed, serial } => Ok(BlockSpec::random(*seed, serial.clone())),
        MockSource::Block(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading block description {}", path.display()))?;
            BlockSpec::from_toml(&text)
                .with_context(|| format!("in block description {}", path.display()))
        }
    }
}

/// Opens the board `selector` names, with the simulated rig for a simulated block.
pub async fn open(
    selector: &BoardSelector,
    config: &Config,
    pacing: mock::Pacing,
) -> anyhow::Result<OpenedBoard> {
    open_with_rig(selector, config, pacing, &RigChoice::Auto).await
}

/// Opens the board `selector` names and the rig `rig` names.
pub async fn open_with_rig(
    selector: &BoardSelector,
    config: &Config,
    pacing: mock::Pacing,
    rig: &RigChoice,
) -> anyhow::Result<OpenedBoard> {
    open_with_fixtures(selector, config, pacing, rig, &ChamberChoice::Auto).await
}

/// Opens the board `selector` names, the rig `rig` names and the chamber `chamber` names.
pub async fn open_with_fixtures(
    selector: &BoardSelector,
    config: &Config,
    pacing: mock::Pacing,
    rig: &RigChoice,
    chamber: &ChamberChoice,
) -> anyhow::Result<OpenedBoard> {
    if let BoardSelector::Mock { source, transport } = selector {
        let spec = mock_spec(source)?;
        let rig = MockRig::Choice(rig);
        return open_mock_inner(spec, *transport, config, pacing, rig, chamber).await;
    }
    let mut opened = open_real(selector, config).await?;
    opened.rig = open_rig(rig).await?;
    opened.chamber = super::chambers::open_chamber(chamber, config).await?;
    Ok(opened)
}

async fn open_real(selector: &BoardSelector, config: &Config) -> anyhow::Result<OpenedBoard> {
    match selector {
        BoardSelector::Can { bus, node_id } => {
            let node_id = node_id.unwrap_or(config.station.can.node_id);
            let link = open_bus(bus).await?;
            let board = CanBoard::connect(link, node_id, config.can_settings()).await?;
            Ok(OpenedBoard {
                board: Box::new(board),
                rig: None,
                chamber: None,
                truth: None,
                server: None,
            })
        }
        BoardSelector::Serial { path, baud } => {
            let mut serial = config.serial_settings();
            if let Some(baud) = baud {
                serial.baud = *baud;
            }
            let board = open_serial(path, &serial, config.link_settings())?;
            Ok(OpenedBoard {
                board: Box::new(board),
                rig: None,
                chamber: None,
                truth: None,
                server: None,
            })
        }
        BoardSelector::Mock { .. } => anyhow::bail!("a simulated block is not a real board"),
    }
}

/// Serves `spec` as a simulated block on `transport` and opens it, with the simulated rig.
/// `pacing` applies to the pty transport (the others always run on simulated time).
pub async fn open_mock(
    spec: BlockSpec,
    transport: MockTransport,
    config: &Config,
    pacing: mock::Pacing,
) -> anyhow::Result<OpenedBoard> {
    open_mock_with_rig(spec, transport, config, pacing, &RigChoice::Auto).await
}

/// [`open_mock`] with the rig `rig` names moving the simulated block.
pub async fn open_mock_with_rig(
    spec: BlockSpec,
    transport: MockTransport,
    config: &Config,
    pacing: mock::Pacing,
    rig: &RigChoice,
) -> anyhow::Result<OpenedBoard> {
    let rig = MockRig::Choice(rig);
    open_mock_inner(spec, transport, config, pacing, rig, &ChamberChoice::Auto).await
}

/// Opens the board `selector` names with `lead` moving the block (for a simulated block,
/// the simulated rig follows it; `None`: the simulated rig alone, or no rig for a real
/// board).
pub async fn open_with_lead(
    selector: &BoardSelector,
    config: &Config,
    pacing: mock::Pacing,
    lead: Option<Box<dyn Rig>>,
) -> anyhow::Result<OpenedBoard> {
    if let BoardSelector::Mock { source, transport } = selector {
        let spec = mock_spec(source)?;
        let rig = match lead {
            Some(lead) => MockRig::Lead(lead),
            None => MockRig::Choice(&RigChoice::Auto),
        };
        return open_mock_inner(spec, *transport, config, pacing, rig, &ChamberChoice::Auto).await;
    }
    let mut opened = open_real(selector, config).await?;
    opened.rig = lead;
    Ok(opened)
}

async fn open_mock_inner(
    spec: BlockSpec,
    transport: MockTransport,
    config: &Config,
    pacing: mock::Pacing,
    rig: MockRig<'_>,
    chamber: &ChamberChoice,
) -> anyhow::Result<OpenedBoard> {
    let mut device = SimDevice::new(spec.clone());
    let (rig, rig_server) = mock_rig(rig, &mut device, config).await?;
    let (chamber, chamber_server) =
        super::chambers::mock_chamber(chamber, &mut device, config).await?;
    let (board, server): (Box<dyn Board>, _) = match transport {
        MockTransport::Direct => (Box::new(SimBoard::new(device)), None),
        MockTransport::InProcess => (
            Box::new(mock::in_process(device, config.link_settings())),
            None,
        ),
        MockTransport::Pty => {
            let server = PtyBoardServer::start(device, pacing)?;
            let board = open_serial(
                server.path(),
                &config.serial_settings(),
                config.link_settings(),
            )?;
            (Box::new(board), Some(Box::new(server) as KeepAlive))
        }
        MockTransport::CanSim => {
            let node_id = config.station.can.node_id;
            let board = mock::can_in_process(device, node_id, config.can_settings()).await?;
            (Box::new(board), None)
        }
        MockTransport::CanSlcan => {
            let c = &config.station.can;
            let server = SlcanBlockServer::start(device, c.node_id)?;
            let link = open_bus(&format!("slcan:{}@{}", server.path(), c.bitrate)).await?;
            let board = CanBoard::connect(link, c.node_id, config.can_settings()).await?;
            (Box::new(board), Some(Box::new(server) as KeepAlive))
        }
    };
    let servers: Vec<KeepAlive> = [server, rig_server, chamber_server]
        .into_iter()
        .flatten()
        .collect();
    let server = (!servers.is_empty()).then(|| Box::new(servers) as KeepAlive);
    Ok(OpenedBoard {
        board,
        rig: Some(rig),
        chamber: Some(chamber),
        truth: Some(spec),
        server,
    })
}
