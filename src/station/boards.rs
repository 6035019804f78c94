//! Opening the board a [`BoardSelector`] names: a serial port, or a simulated block on the
//! transport it asks for.

use anyhow::Context;
use strapcal_drivers::Board;
use strapcal_drivers::can::{CanBoard, open_bus};
use strapcal_drivers::mock::{
    self, BlockSpec, PtyBoardServer, SimBoard, SimDevice, SlcanBlockServer,
};
use strapcal_drivers::transport::open_serial;

use crate::config::Config;
use crate::selector::{BoardSelector, MockSource, MockTransport};

/// Whatever serves a simulated block (a pty server, an slcan adapter); dropping it stops it.
pub type KeepAlive = Box<dyn Send>;

/// An open board, and what keeps a simulated one alive.
pub struct OpenedBoard {
    /// The board.
    pub board: Box<dyn Board>,
    /// For a simulated block, its description (the truth behind the estimates).
    pub truth: Option<BlockSpec>,
    /// For a simulated block on a pty, its server (stops when dropped).
    pub server: Option<KeepAlive>,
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

/// Opens the board `selector` names.
pub async fn open(
    selector: &BoardSelector,
    config: &Config,
    pacing: mock::Pacing,
) -> anyhow::Result<OpenedBoard> {
    match selector {
        BoardSelector::Can { bus, node_id } => {
            let node_id = node_id.unwrap_or(config.station.can.node_id);
            let link = open_bus(bus).await?;
            let board = CanBoard::connect(link, node_id, config.can_settings()).await?;
            Ok(OpenedBoard {
                board: Box::new(board),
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
                truth: None,
                server: None,
            })
        }
        BoardSelector::Mock { source, transport } => {
            let spec = mock_spec(source)?;
            open_mock(spec, *transport, config, pacing).await
        }
    }
}

/// Serves `spec` as a simulated block on `transport` and opens it. `pacing` applies to the
/// pty transport (the others always run on simulated time).
pub async fn open_mock(
    spec: BlockSpec,
    transport: MockTransport,
    config: &Config,
    pacing: mock::Pacing,
) -> anyhow::Result<OpenedBoard> {
    let device = SimDevice::new(spec.clone());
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
    Ok(OpenedBoard {
        board,
        truth: Some(spec),
        server,
    })
}
