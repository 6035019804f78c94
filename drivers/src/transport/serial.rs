//! Serial ports through the `serialport` crate, bridged to an async byte stream.
//!
//! `serialport` is blocking; [`serial_bridge`] runs one reader and one writer thread per
//! port and hands the async side a `tokio::io::DuplexStream`. The reader thread polls with
//! a short timeout; when the port fails (board unplugged, pty closed) the duplex ends and
//! the board sees end-of-stream, i.e. [`crate::ErrorKind::Disconnected`].
//!
//! Line settings default to protocol v1's 921600 baud, 8 data bits, no parity, 1 stop bit,
//! no flow control.

use std::io::{ErrorKind as IoKind, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serialport::SerialPort;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

use super::{LinkSettings, StreamBoard};
use crate::{Error, ErrorKind, Result};

/// Line settings of a serial port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialSettings {
    /// Baud rate (protocol v1 default: 921600).
    pub baud: u32,
}

impl Default for SerialSettings {
    fn default() -> Self {
        Self { baud: 921_600 }
    }
}

const POLL: Duration = Duration::from_millis(20);

/// Opens the serial port at `path` (8N1, no flow control) as a protocol v1 board.
///
/// Must be called inside a tokio runtime.
pub fn open_serial(
    path: &str,
    serial: &SerialSettings,
    link: LinkSettings,
) -> Result<StreamBoard<DuplexStream>> {
    let port = serialport::new(path, serial.baud)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .timeout(POLL)
        .open()
        .map_err(|e| {
            Error::new(
                ErrorKind::Io,
                format!("opening serial port {path} at {} baud: {e}", serial.baud),
            )
        })?;
    let _ = port.clear(serialport::ClearBuffer::All);
    let stream = serial_bridge(port, path)?;
    Ok(StreamBoard::new(stream, format!("serial:{path}"), link))
}

/// Bridges a blocking serial port to an async byte stream (see the module docs).
///
/// Must be called inside a tokio runtime.
pub fn serial_bridge(port: Box<dyn SerialPort>, name: &str) -> Result<DuplexStream> {
    let handle = tokio::runtime::Handle::try_current().map_err(|e| {
        Error::new(
            ErrorKind::Io,
            format!("serial bridge for {name} needs a tokio runtime: {e}"),
        )
    })?;
    let mut reader_port = port
        .try_clone()
        .map_err(|e| Error::new(ErrorKind::Io, format!("cloning serial port {name}: {e}")))?;
    let mut writer_port = port;
    let _ = reader_port.set_timeout(POLL);
    let (near, far) = tokio::io::duplex(64 * 1024);
    let (mut far_read, mut far_write) = tokio::io::split(far);
    let closed = Arc::new(AtomicBool::new(false));

    let reader_closed = Arc::clone(&closed);
    let reader_handle = handle.clone();
    let reader_name = name.to_owned();
    std::thread::Builder::new()
        .name(format!("serial-rx {name}"))
        .spawn(move || {
            let mut buf = vec![0u8; 4096];
            while !reader_closed.load(Ordering::Relaxed) {
                match reader_port.read(&mut buf) {
                    // serialport reports a quiet line as TimedOut; 0 bytes is end of file
                    // (the other end of a pty closed, the device is gone).
                    Ok(0) => {
                        tracing::debug!(port = %reader_name, "serial port reached end of file; closing link");
                        break;
                    }
                    Ok(n) => {
                        if reader_handle.block_on(far_write.write_all(&buf[..n])).is_err() {
                            break;
                        }
                    }
                    Err(e) if matches!(e.kind(), IoKind::TimedOut | IoKind::WouldBlock | IoKind::Interrupted) => {}
                    Err(e) => {
                        tracing::debug!(port = %reader_name, error = %e, "serial port read failed; closing link");
                        break;
                    }
                }
            }
            reader_closed.store(true, Ordering::Relaxed);
            // End of stream for the async side. Dropping far_write is not enough: the duplex
            // stays open while the writer thread holds its other half.
            let _ = reader_handle.block_on(far_write.shutdown());
        })
        .map_err(|e| Error::new(ErrorKind::Io, format!("starting reader thread for {name}: {e}")))?;

    let writer_name = name.to_owned();
    std::thread::Builder::new()
        .name(format!("serial-tx {name}"))
        .spawn(move || {
            let mut buf = vec![0u8; 4096];
            loop {
                match handle.block_on(far_read.read(&mut buf)) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        if let Err(e) = writer_port.write_all(&buf[..n]).and_then(|()| writer_port.flush()) {
                            tracing::debug!(port = %writer_name, error = %e, "serial port write failed; closing link");
                            break;
                        }
                    }
                }
            }
            closed.store(true, Ordering::Relaxed);
        })
        .map_err(|e| Error::new(ErrorKind::Io, format!("starting writer thread for {name}: {e}")))?;
    Ok(near)
}
