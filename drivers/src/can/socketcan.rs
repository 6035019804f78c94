//! SocketCAN (Linux): a kernel CAN interface (`can0`, `vcan0`) as a [`CanBus`], through the
//! `socketcan` crate's tokio support.
//!
//! The interface must exist and be up with its bitrate set (`ip link set can0 up type can
//! bitrate 1000000`); opening does not configure it. Error frames are requested from the
//! kernel (`CAN_RAW_ERR_FILTER` = all) and become [`CanEvent::Error`]: bus-off as
//! [`BusError::BusOff`], a controller receive overflow as [`BusError::Overrun`], anything
//! else as [`BusError::ErrorFrame`].

use std::time::Duration;

use async_trait::async_trait;
use socketcan::{EmbeddedFrame, ErrorCause, ExtendedId, Id, SocketOptions, StandardId};

use super::bus::CanBus;
use super::frame::{BusError, CanEvent, CanFrame, CanId};
use crate::{Error, ErrorKind, Result};

/// A CAN bus reached through a SocketCAN interface.
pub struct SocketCanBus {
    socket: socketcan::tokio::CanSocket,
    interface: String,
}

impl SocketCanBus {
    /// Opens the SocketCAN interface `interface`. Must be called inside a tokio runtime.
    pub fn open(interface: &str) -> Result<Self> {
        let socket = socketcan::tokio::CanSocket::open(interface).map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!(
                    "opening SocketCAN interface {interface}: {e} (does it exist and is it up? \
                     `ip link set {interface} up type can bitrate 1000000`)"
                ),
            )
        })?;
        socket.set_error_filter_accept_all().map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("asking {interface} for error frames: {e}"),
            )
        })?;
        Ok(Self {
            socket,
            interface: interface.to_owned(),
        })
    }
}

/// Our frame as a `socketcan` frame.
pub fn to_socketcan(frame: &CanFrame) -> Result<socketcan::CanFrame> {
    let id: Id = match frame.id() {
        CanId::Standard(id) => StandardId::new(id).map(Id::Standard),
        CanId::Extended(id) => ExtendedId::new(id).map(Id::Extended),
    }
    .ok_or_else(|| {
        Error::new(
            ErrorKind::InvalidInput,
            format!("CAN id of {frame} out of range"),
        )
    })?;
    let converted = if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, frame.len())
    } else {
        socketcan::CanFrame::new(id, frame.data())
    };
    converted.ok_or_else(|| {
        Error::new(
            ErrorKind::InvalidInput,
            format!("{frame} is not a valid SocketCAN frame"),
        )
    })
}

/// A `socketcan` frame as our event.
pub fn from_socketcan(frame: socketcan::CanFrame) -> Result<CanEvent> {
    if let socketcan::CanFrame::Error(error) = frame {
        let error = error.into_error();
        let bus_error = if error.causes().any(|c| matches!(c, ErrorCause::BusOff)) {
            BusError::BusOff
        } else if error
            .causes()
            .any(|c| matches!(c, ErrorCause::Controller(p) if p.bits() & 0x03 != 0))
        {
            // CAN_ERR_CRTL_RX_OVERFLOW (0x01) / CAN_ERR_CRTL_TX_OVERFLOW (0x02).
            BusError::Overrun
        } else {
            BusError::ErrorFrame
        };
        return Ok(CanEvent::Error(bus_error));
    }
    let id = match frame.id() {
        Id::Standard(id) => CanId::Standard(id.as_raw()),
        Id::Extended(id) => CanId::Extended(id.as_raw()),
    };
    let ours = if frame.is_remote_frame() {
        CanFrame::remote(id, frame.dlc().min(8) as u8)?
    } else {
        CanFrame::new(id, frame.data())?
    };
    Ok(CanEvent::Frame(ours))
}

#[async_trait]
impl CanBus for SocketCanBus {
    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        let converted = to_socketcan(frame)?;
        self.socket.write_frame(converted).await.map_err(|e| {
            Error::new(
                ErrorKind::Disconnected,
                format!("sending {frame} on SocketCAN {}: {e}", self.interface),
            )
        })
    }

    async fn recv(&mut self, timeout: Duration) -> Result<Option<CanEvent>> {
        match tokio::time::timeout(timeout, self.socket.read_frame()).await {
            Err(_) => Ok(None),
            Ok(Ok(frame)) => from_socketcan(frame).map(Some),
            Ok(Err(e)) => Err(Error::new(
                ErrorKind::Disconnected,
                format!("reading SocketCAN {}: {e}", self.interface),
            )),
        }
    }

    fn describe(&self) -> String {
        format!("socketcan:{}", self.interface)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways() {
        let frames = [
            CanFrame::standard(0x185, &[1, 2, 3, 4, 5, 6, 7]).unwrap(),
            CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[]).unwrap(),
            CanFrame::remote(CanId::Standard(0x705), 1).unwrap(),
            CanFrame::remote(CanId::Extended(0x1FFF_FFFF), 8).unwrap(),
        ];
        for frame in frames {
            let there = to_socketcan(&frame).unwrap();
            assert_eq!(from_socketcan(there).unwrap(), CanEvent::Frame(frame));
        }
    }

    #[test]
    fn error_frames_become_bus_errors() {
        // linux/can/error.h: CAN_ERR_BUSOFF 0x40, CAN_ERR_CRTL 0x04 (data[1] 0x01 RX overflow),
        // CAN_ERR_PROT 0x08.
        let cases = [
            (0x40, [0u8; 8], BusError::BusOff),
            (0x04, [0, 0x01, 0, 0, 0, 0, 0, 0], BusError::Overrun),
            (0x08, [0, 0, 0x04, 0x0A, 0, 0, 0, 0], BusError::ErrorFrame),
        ];
        for (bits, data, expected) in cases {
            let frame = socketcan::CanErrorFrame::new_error(bits, &data).unwrap();
            let event = from_socketcan(socketcan::CanFrame::Error(frame)).unwrap();
            assert_eq!(event, CanEvent::Error(expected), "class bits 0x{bits:X}");
        }
    }

    #[test]
    fn a_missing_interface_is_an_io_error_naming_it() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let _guard = runtime.enter();
        let err = SocketCanBus::open("nocan9").err().unwrap();
        assert_eq!(err.kind(), ErrorKind::Io, "{err}");
        assert!(err.to_string().contains("nocan9"), "{err}");
    }
}
