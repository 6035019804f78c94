//! Opening a CAN bus from a selector text, as configuration and the CLI name it.
//!
//! ```text
//! slcan:/dev/ttyACM0          slcan adapter on a serial port, 1 Mbit/s
//! slcan:/dev/pts/3@500000     … at 500 kbit/s (any of the S0–S8 rates)
//! socketcan:can0              SocketCAN interface (Linux; bitrate set with `ip link`)
//! ```

use std::time::Duration;

use async_trait::async_trait;

use super::bus::CanBus;
use super::frame::{CanEvent, CanFrame};
use super::slcan::{SlcanBitrate, open_slcan};
use crate::{Error, ErrorKind, Result};

#[async_trait]
impl CanBus for Box<dyn CanBus> {
    async fn send(&mut self, frame: &CanFrame) -> Result<()> {
        (**self).send(frame).await
    }
    async fn recv(&mut self, timeout: Duration) -> Result<Option<CanEvent>> {
        (**self).recv(timeout).await
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
}

/// Opens the bus `selector` names (see the module docs). Must be called inside a tokio runtime.
pub async fn open_bus(selector: &str) -> Result<Box<dyn CanBus>> {
    let invalid = |why: &str| {
        Error::new(
            ErrorKind::InvalidInput,
            format!(
                "CAN bus selector {selector:?}: {why} (expected slcan:PATH[@BITRATE] or socketcan:IFACE)"
            ),
        )
    };
    let (kind, rest) = selector.split_once(':').ok_or_else(|| invalid("no kind"))?;
    match kind {
        "slcan" => {
            let (path, bitrate) = match rest.rsplit_once('@') {
                Some((path, rate)) => {
                    let bits_per_s: u32 = rate
                        .parse()
                        .map_err(|_| invalid("bitrate is not a number"))?;
                    let bitrate = SlcanBitrate::from_bits_per_s(bits_per_s)
                        .ok_or_else(|| invalid("slcan bitrates are 10000 20000 50000 100000 125000 250000 500000 800000 1000000"))?;
                    (path, bitrate)
                }
                None => (rest, SlcanBitrate::MBIT_1),
            };
            if path.is_empty() {
                return Err(invalid("no serial port path"));
            }
            Ok(Box::new(open_slcan(path, bitrate).await?))
        }
        #[cfg(target_os = "linux")]
        "socketcan" if !rest.is_empty() => {
            Ok(Box::new(super::socketcan::SocketCanBus::open(rest)?))
        }
        #[cfg(not(target_os = "linux"))]
        "socketcan" => Err(invalid("SocketCAN exists on Linux only")),
        _ => Err(invalid("unknown kind or empty name")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn bad_selectors_are_invalid_input_naming_the_selector() {
        for selector in [
            "",
            "can0",
            "slcan:",
            "slcan:/dev/x@33",
            "slcan:/dev/x@fast",
            "socketcan:",
            "pcan:usb1",
        ] {
            let err = open_bus(selector).await.err().unwrap();
            assert_eq!(err.kind(), ErrorKind::InvalidInput, "{selector}: {err}");
            assert!(err.to_string().contains(&format!("{selector:?}")), "{err}");
        }
        let err = open_bus("slcan:/dev/does-not-exist").await.err().unwrap();
        assert_eq!(err.kind(), ErrorKind::Io, "{err}");
    }
}
