//! CAN frames and bus events: what travels on a CAN bus, independent of the adapter.
//!
//! A [`CanFrame`] is a classical CAN 2.0 frame: an 11-bit ([`CanId::Standard`]) or 29-bit
//! ([`CanId::Extended`]) identifier, 0–8 data bytes, or a remote request (RTR) with a
//! requested length and no data. Error frames are not frames a node sends on purpose; they
//! reach the host as a distinct [`CanEvent::Error`].

use std::fmt;

use crate::{Error, ErrorKind, Result};

/// Largest 11-bit identifier.
pub const STANDARD_ID_MAX: u16 = 0x7FF;
/// Largest 29-bit identifier.
pub const EXTENDED_ID_MAX: u32 = 0x1FFF_FFFF;
/// Most data bytes in a classical CAN frame.
pub const MAX_DATA_LEN: usize = 8;

/// A CAN identifier: 11-bit standard or 29-bit extended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CanId {
    /// 11-bit identifier (CAN 2.0A), 0..=0x7FF.
    Standard(u16),
    /// 29-bit identifier (CAN 2.0B), 0..=0x1FFF_FFFF.
    Extended(u32),
}

impl CanId {
    /// An 11-bit identifier, if `id` fits.
    pub fn standard(id: u16) -> Result<Self> {
        if id > STANDARD_ID_MAX {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CAN id 0x{id:X} does not fit 11 bits (max 0x7FF)"),
            ));
        }
        Ok(Self::Standard(id))
    }

    /// A 29-bit identifier, if `id` fits.
    pub fn extended(id: u32) -> Result<Self> {
        if id > EXTENDED_ID_MAX {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CAN id 0x{id:X} does not fit 29 bits (max 0x1FFFFFFF)"),
            ));
        }
        Ok(Self::Extended(id))
    }

    /// The identifier's numeric value.
    pub fn raw(self) -> u32 {
        match self {
            Self::Standard(id) => u32::from(id),
            Self::Extended(id) => id,
        }
    }

    /// Whether this is a 29-bit identifier.
    pub fn is_extended(self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Standard(id) => write!(f, "{id:03X}"),
            Self::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// A classical CAN data or remote (RTR) frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    id: CanId,
    rtr: bool,
    len: u8,
    data: [u8; MAX_DATA_LEN],
}

impl CanFrame {
    /// A data frame with `data` (0–8 bytes).
    pub fn new(id: CanId, data: &[u8]) -> Result<Self> {
        if data.len() > MAX_DATA_LEN {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CAN frame {id} with {} data bytes (max 8)", data.len()),
            ));
        }
        let mut bytes = [0; MAX_DATA_LEN];
        bytes[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            rtr: false,
            len: data.len() as u8,
            data: bytes,
        })
    }

    /// A data frame on an 11-bit id; an error if the id or the length is out of range.
    pub fn standard(id: u16, data: &[u8]) -> Result<Self> {
        Self::new(CanId::standard(id)?, data)
    }

    /// A remote request (RTR) for `len` (0–8) bytes.
    pub fn remote(id: CanId, len: u8) -> Result<Self> {
        if usize::from(len) > MAX_DATA_LEN {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CAN remote frame {id} requesting {len} bytes (max 8)"),
            ));
        }
        Ok(Self {
            id,
            rtr: true,
            len,
            data: [0; MAX_DATA_LEN],
        })
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// Whether this is a remote request.
    pub fn is_remote(&self) -> bool {
        self.rtr
    }

    /// The data length code: data bytes, or bytes requested by a remote frame.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the frame carries no data bytes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

impl fmt::Display for CanFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} [{}]", self.id, self.len)?;
        if self.rtr {
            return f.write_str(" RTR");
        }
        for byte in self.data() {
            write!(f, " {byte:02X}")?;
        }
        Ok(())
    }
}

/// A bus-level error reported by the controller or adapter, not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum BusError {
    /// An error frame was seen on the bus (bit, stuff, CRC, form or ACK error).
    ErrorFrame,
    /// The controller went bus-off: it takes no further part until restarted.
    BusOff,
    /// The controller or adapter dropped received frames (receive buffer overrun).
    Overrun,
    /// The adapter refused a command (slcan BEL reply).
    AdapterRefused,
}

impl fmt::Display for BusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::ErrorFrame => "error frame on the bus",
            Self::BusOff => "controller is bus-off",
            Self::Overrun => "receive overrun (frames lost)",
            Self::AdapterRefused => "adapter refused a command",
        })
    }
}

/// What a CAN interface delivers: a frame or a bus error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CanEvent {
    /// A received data or remote frame.
    Frame(CanFrame),
    /// A bus error (error frame, bus-off, overrun).
    Error(BusError),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_range_checked() {
        assert!(CanId::standard(0x7FF).is_ok());
        assert_eq!(
            CanId::standard(0x800).unwrap_err().kind(),
            ErrorKind::InvalidInput
        );
        assert!(CanId::extended(EXTENDED_ID_MAX).is_ok());
        assert!(CanId::extended(EXTENDED_ID_MAX + 1).is_err());
    }

    #[test]
    fn frames_hold_zero_to_eight_bytes_and_rtr_has_no_data() {
        let id = CanId::Standard(0x123);
        assert!(CanFrame::new(id, &[]).unwrap().is_empty());
        assert_eq!(CanFrame::new(id, &[1; 8]).unwrap().data(), &[1; 8]);
        assert!(CanFrame::new(id, &[1; 9]).is_err());
        let rtr = CanFrame::remote(id, 4).unwrap();
        assert!(rtr.is_remote());
        assert_eq!((rtr.len(), rtr.data()), (4, &[][..]));
        assert!(CanFrame::remote(id, 9).is_err());
        assert_eq!(
            CanFrame::new(CanId::Extended(0x1234), &[0xAB])
                .unwrap()
                .to_string(),
            "00001234 [1] AB"
        );
    }
}
