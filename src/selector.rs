//! Board selectors: how a configuration or the CLI names a board, not a type.
//!
//! - `serial:/dev/ttyUSB0` or `serial:/dev/ttyUSB0@115200`: a block on a serial port;
//! - `mock:seed=7[,serial=SB-7][,transport=pty|in-process|direct]`: a simulated block drawn
//!   from a seed (the serial number defaults to `SIM-<seed>`);
//! - `mock:block=path/to/block.toml[,transport=...]`: a simulated block from its description;
//! - `can:slcan:/dev/ttyACM0[@500000][,node=N]` or `can:socketcan:can0[,node=N]`: a block on a
//!   CAN bus, spoken to through the CANopen mapping (docs/protocol.md §9).
//!
//! The default mock transport is `pty`: the simulated block is served on a pseudo-terminal
//! and reached through the same `serialport` code as real hardware.

use std::fmt;
use std::path::PathBuf;

use anyhow::{Context, bail};
use strapcal_drivers::SerialNumber;

/// How the station reaches a simulated block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum MockTransport {
    /// Protocol v1 on a pseudo-terminal through `serialport` (the real serial path).
    #[default]
    Pty,
    /// Protocol v1 on an in-process pipe.
    InProcess,
    /// The simulated device as a `Board`, without bytes (fastest).
    Direct,
    /// The CANopen mapping on an in-process simulated CAN bus.
    CanSim,
    /// The CANopen mapping behind a simulated slcan USB-CAN adapter on a pseudo-terminal.
    CanSlcan,
}

/// What moves the block for the sensor procedures (`--rig`).
///
/// - `auto` (default): a simulated block brings its simulated rig; a real board has none;
/// - `sim`: the simulated rig (simulated blocks only);
/// - `sim-positioner`: the simulated motorized positioner on a pseudo-terminal, spoken to
///   by the serial rig driver (`docs/rig.md`) — simulated blocks only;
/// - `prompt`: operator prompts on the terminal (with a simulated block, the simulated block
///   follows what the operator confirms);
/// - `serial:/dev/ttyUSB1[@115200]`: a motorized positioner / rate table.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum RigChoice {
    /// The simulated rig for simulated blocks, none otherwise.
    #[default]
    Auto,
    /// The simulated rig.
    Sim,
    /// The simulated positioner over a pty and the serial rig driver.
    SimPositioner,
    /// Operator prompts on stdin/stdout.
    Prompt,
    /// A positioner on a serial port.
    Serial {
        /// Port path.
        path: String,
        /// Baud rate, if not 115200.
        baud: Option<u32>,
    },
}

impl fmt::Display for RigChoice {
    /// The `--rig` spelling.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Auto => f.write_str("auto"),
            Self::Sim => f.write_str("sim"),
            Self::SimPositioner => f.write_str("sim-positioner"),
            Self::Prompt => f.write_str("prompt"),
            Self::Serial { path, baud: None } => write!(f, "serial:{path}"),
            Self::Serial {
                path,
                baud: Some(b),
            } => write!(f, "serial:{path}@{b}"),
        }
    }
}

impl RigChoice {
    /// Parses `auto`, `sim`, `sim-positioner`, `prompt` or `serial:PATH[@BAUD]`.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        Ok(match text {
            "auto" => Self::Auto,
            "sim" => Self::Sim,
            "sim-positioner" => Self::SimPositioner,
            "prompt" => Self::Prompt,
            _ => {
                let Some(rest) = text.strip_prefix("serial:") else {
                    bail!(
                        "unknown rig {text:?}: expected auto, sim, sim-positioner, prompt or \
                         serial:PATH[@BAUD]"
                    );
                };
                let (path, baud) = port_and_baud(rest, "rig", text)?;
                Self::Serial { path, baud }
            }
        })
    }
}

/// What holds the block at temperature for procedure `thermal` (`--chamber`).
///
/// - `auto` (default): a simulated block brings its simulated chamber; a real board has none;
/// - `sim`: the simulated chamber (simulated blocks only);
/// - `sim-serial`: the simulated chamber served on a pseudo-terminal, spoken to by the serial
///   chamber driver (`docs/chamber.md`) — simulated blocks only;
/// - `prompt`: a manual chamber: the operator sets it and types the probe's reading;
/// - `serial:/dev/ttyUSB2[@BAUD]`: a chamber controller on a serial port.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum ChamberChoice {
    /// The simulated chamber for simulated blocks, none otherwise.
    #[default]
    Auto,
    /// The simulated chamber.
    Sim,
    /// The simulated chamber over a pty and the serial chamber driver.
    SimSerial,
    /// A manual chamber, operator prompts on stdin/stdout.
    Prompt,
    /// A chamber controller on a serial port.
    Serial {
        /// Port path.
        path: String,
        /// Baud rate, if not the driver's default.
        baud: Option<u32>,
    },
}

impl fmt::Display for ChamberChoice {
    /// The `--chamber` spelling.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Auto => f.write_str("auto"),
            Self::Sim => f.write_str("sim"),
            Self::SimSerial => f.write_str("sim-serial"),
            Self::Prompt => f.write_str("prompt"),
            Self::Serial { path, baud: None } => write!(f, "serial:{path}"),
            Self::Serial {
                path,
                baud: Some(b),
            } => write!(f, "serial:{path}@{b}"),
        }
    }
}

impl ChamberChoice {
    /// Parses `auto`, `sim`, `sim-serial`, `prompt` or `serial:PATH[@BAUD]`.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        Ok(match text {
            "auto" => Self::Auto,
            "sim" => Self::Sim,
            "sim-serial" => Self::SimSerial,
            "prompt" => Self::Prompt,
            _ => {
                let Some(rest) = text.strip_prefix("serial:") else {
                    bail!(
                        "unknown chamber {text:?}: expected auto, sim, sim-serial, prompt or \
                         serial:PATH[@BAUD]"
                    );
                };
                let (path, baud) = port_and_baud(rest, "chamber", text)?;
                Self::Serial { path, baud }
            }
        })
    }
}

/// `PATH[@BAUD]` of a `serial:` selector named `what`.
fn port_and_baud(rest: &str, what: &str, text: &str) -> anyhow::Result<(String, Option<u32>)> {
    let (path, baud) = match rest.rsplit_once('@') {
        Some((p, b)) => (
            p,
            Some(
                b.parse::<u32>()
                    .with_context(|| format!("{what} {text:?}: baud rate {b:?}"))?,
            ),
        ),
        None => (rest, None),
    };
    if path.is_empty() {
        bail!("{what} {text:?}: empty port path");
    }
    Ok((path.to_owned(), baud))
}

/// Where a simulated block's description comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MockSource {
    /// Drawn within datasheet ranges from a seed.
    Seed {
        /// The seed.
        seed: u64,
        /// Its serial number.
        serial: SerialNumber,
    },
    /// Read from a block TOML file.
    Block(PathBuf),
}

/// A board, as named in configuration or on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BoardSelector {
    /// A block on a serial port.
    Serial {
        /// Port path.
        path: String,
        /// Baud rate, if not the configured one.
        baud: Option<u32>,
    },
    /// A CANopen block on a CAN bus (`can:slcan:/dev/ttyACM0@500000[,node=N]`,
    /// `can:socketcan:can0[,node=N]`).
    Can {
        /// The bus selector (`slcan:PATH[@BITRATE]` or `socketcan:IFACE`).
        bus: String,
        /// The CANopen node id, if not the configured one.
        node_id: Option<u8>,
    },
    /// A simulated block.
    Mock {
        /// Its description.
        source: MockSource,
        /// How to reach it.
        transport: MockTransport,
    },
}

/// A stable seed for a serial number (FNV-1a), so `--serial SN` always gives the same block.
pub fn seed_for_serial(serial: &SerialNumber) -> u64 {
    serial
        .as_str()
        .bytes()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        })
}

impl BoardSelector {
    /// Parses a selector; the error says which part is wrong.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let (scheme, rest) = text.split_once(':').unwrap_or((text, ""));
        match scheme {
            "serial" => {
                if rest.is_empty() {
                    bail!("serial selector needs a port path, e.g. serial:/dev/ttyUSB0");
                }
                match rest.rsplit_once('@') {
                    Some((path, baud)) => {
                        let baud = baud
                            .parse()
                            .with_context(|| format!("baud rate {baud:?} is not a number"))?;
                        Ok(Self::Serial {
                            path: path.to_owned(),
                            baud: Some(baud),
                        })
                    }
                    None => Ok(Self::Serial {
                        path: rest.to_owned(),
                        baud: None,
                    }),
                }
            }
            "can" => {
                let (bus, node_id) = match rest.rsplit_once(",node=") {
                    Some((bus, node)) => {
                        let node: u8 = node
                            .parse()
                            .with_context(|| format!("node id {node:?} is not a number"))?;
                        if !(1..=127).contains(&node) {
                            bail!("CANopen node id {node} is outside 1-127");
                        }
                        (bus, Some(node))
                    }
                    None => (rest, None),
                };
                if !(bus.starts_with("slcan:") || bus.starts_with("socketcan:")) {
                    bail!("CAN bus {bus:?} (expected slcan:PATH[@BITRATE] or socketcan:IFACE)");
                }
                Ok(Self::Can {
                    bus: bus.to_owned(),
                    node_id,
                })
            }
            "mock" => {
                let (mut seed, mut serial, mut block, mut transport) =
                    (None, None, None, MockTransport::default());
                for part in rest.split(',').filter(|p| !p.is_empty()) {
                    let (key, value) = part
                        .split_once('=')
                        .with_context(|| format!("mock option {part:?} is not key=value"))?;
                    match key {
                        "seed" => {
                            seed = Some(
                                value
                                    .parse()
                                    .with_context(|| format!("seed {value:?} is not a number"))?,
                            )
                        }
                        "serial" => {
                            serial = Some(
                                SerialNumber::parse(value)
                                    .with_context(|| format!("serial {value:?}"))?,
                            )
                        }
                        "block" => block = Some(PathBuf::from(value)),
                        "transport" => {
                            transport = match value {
                                "pty" => MockTransport::Pty,
                                "in-process" => MockTransport::InProcess,
                                "direct" => MockTransport::Direct,
                                other => bail!(
                                    "mock transport {other:?} (expected pty, in-process or direct)"
                                ),
                            }
                        }
                        other => bail!(
                            "unknown mock option {other:?} (expected seed, serial, block, transport)"
                        ),
                    }
                }
                let source = match (block, seed, serial) {
                    (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                        bail!("mock: give either block=FILE or seed/serial, not both")
                    }
                    (Some(path), None, None) => MockSource::Block(path),
                    (None, seed, serial) => {
                        let (seed, serial) = match (seed, serial) {
                            (Some(seed), Some(serial)) => (seed, serial),
                            (Some(seed), None) => {
                                (seed, SerialNumber::parse(&format!("SIM-{seed}"))?)
                            }
                            (None, Some(serial)) => (seed_for_serial(&serial), serial),
                            (None, None) => (1, SerialNumber::parse("SIM-1")?),
                        };
                        MockSource::Seed { seed, serial }
                    }
                };
                Ok(Self::Mock { source, transport })
            }
            other => {
                bail!("unknown board kind {other:?} (expected serial:PATH, can:BUS or mock:...)")
            }
        }
    }
}

impl fmt::Display for BoardSelector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Serial {
                path,
                baud: Some(b),
            } => write!(f, "serial:{path}@{b}"),
            Self::Serial { path, baud: None } => write!(f, "serial:{path}"),
            Self::Can {
                bus,
                node_id: Some(n),
            } => write!(f, "can:{bus},node={n}"),
            Self::Can { bus, node_id: None } => write!(f, "can:{bus}"),
            Self::Mock {
                source: MockSource::Seed { seed, serial },
                transport,
            } => {
                write!(
                    f,
                    "mock:seed={seed},serial={serial},transport={transport:?}"
                )
            }
            Self::Mock {
                source: MockSource::Block(p),
                transport,
            } => {
                write!(f, "mock:block={},transport={transport:?}", p.display())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_serial_and_mock_selectors() {
        assert_eq!(
            BoardSelector::parse("serial:/dev/ttyUSB0@115200").unwrap(),
            BoardSelector::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: Some(115_200)
            }
        );
        let BoardSelector::Mock {
            source: MockSource::Seed { seed, serial },
            transport,
        } = BoardSelector::parse("mock:seed=7,transport=direct").unwrap()
        else {
            panic!("not a seeded mock")
        };
        assert_eq!(
            (seed, serial.as_str(), transport),
            (7, "SIM-7", MockTransport::Direct)
        );
    }

    #[test]
    fn rejects_bad_selectors_with_the_part_named() {
        for (text, needle) in [
            ("usb:/x", "usb"),
            ("mock:seed=x", "seed"),
            ("mock:serial=a/b", "serial"),
            ("mock:colour=red", "colour"),
            ("serial:", "port path"),
        ] {
            let err = format!("{:#}", BoardSelector::parse(text).unwrap_err());
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn parses_rig_choices() {
        assert_eq!(RigChoice::parse("prompt").unwrap(), RigChoice::Prompt);
        for text in [
            "auto",
            "sim",
            "sim-serial",
            "prompt",
            "serial:/dev/ttyUSB2",
            "serial:/dev/x@9600",
        ] {
            assert_eq!(ChamberChoice::parse(text).unwrap().to_string(), text);
        }
        for (text, needle) in [
            ("oven", "unknown chamber \"oven\""),
            ("serial:", "empty port path"),
            ("serial:/dev/x@fast", "baud rate \"fast\""),
        ] {
            let e = format!("{:#}", ChamberChoice::parse(text).unwrap_err());
            assert!(e.contains(needle), "{text}: {e}");
        }
        for text in [
            "auto",
            "sim",
            "sim-positioner",
            "prompt",
            "serial:/dev/x",
            "serial:/dev/x@9600",
        ] {
            assert_eq!(RigChoice::parse(text).unwrap().to_string(), text);
        }
        assert_eq!(
            RigChoice::parse("serial:/dev/ttyUSB1@9600").unwrap(),
            RigChoice::Serial {
                path: "/dev/ttyUSB1".into(),
                baud: Some(9600)
            }
        );
        for (text, needle) in [
            ("table", "unknown rig"),
            ("serial:x@fast", "baud"),
            ("serial:", "empty"),
        ] {
            let err = format!("{:#}", RigChoice::parse(text).unwrap_err());
            assert!(err.contains(needle), "{text}: {err}");
        }
    }

    #[test]
    fn same_serial_same_seed() {
        let sn = SerialNumber::parse("SB-42").unwrap();
        assert_eq!(seed_for_serial(&sn), seed_for_serial(&sn.clone()));
        assert_ne!(
            seed_for_serial(&sn),
            seed_for_serial(&SerialNumber::parse("SB-43").unwrap())
        );
    }
}
