//! The host side of a simulated line-protocol instrument (the positioner of `docs/rig.md`,
//! the chamber of `docs/chamber.md`): reading one command line at a time, at most 256 bytes.

use tokio::io::{AsyncBufReadExt, AsyncRead, AsyncReadExt, BufReader};

/// The longest command line an instrument takes, bytes (CR LF included).
pub(crate) const MAX_LINE: u64 = 256;

/// What the host sent.
pub(crate) enum CommandLine {
    /// A line, lossily decoded, with its line end.
    Text(String),
    /// A line over [`MAX_LINE`] bytes, skipped to its end (answered `ERR 2 line too long`).
    TooLong,
}

/// The next command line from `reader`; `None` when the host closed the link.
pub(crate) async fn next_line<R: AsyncRead + Unpin>(
    reader: &mut BufReader<R>,
) -> std::io::Result<Option<CommandLine>> {
    let mut bytes = Vec::new();
    let n = reader.take(MAX_LINE).read_until(b'\n', &mut bytes).await?;
    if n == 0 {
        return Ok(None);
    }
    if bytes.last() != Some(&b'\n') && n as u64 >= MAX_LINE {
        // Skip the rest of the over-long line, 256 bytes at a time.
        loop {
            bytes.clear();
            let n = reader.take(MAX_LINE).read_until(b'\n', &mut bytes).await?;
            if n == 0 || bytes.last() == Some(&b'\n') {
                break;
            }
        }
        return Ok(Some(CommandLine::TooLong));
    }
    Ok(Some(CommandLine::Text(
        String::from_utf8_lossy(&bytes).into_owned(),
    )))
}
