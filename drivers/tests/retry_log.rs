//! What the host logs when a request goes unanswered: "retrying" after each attempt but the
//! last, "giving up" after the last (on main the last attempt also said "retrying").

use std::io::Write;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use strapcal_drivers::mock::tap::tapped_in_process;
use strapcal_drivers::mock::{BlockSpec, SimDevice};
use strapcal_drivers::protocol::msg;
use strapcal_drivers::transport::LinkSettings;
use strapcal_drivers::{Board, ErrorKind, SerialNumber};

/// A log sink the test reads back.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn the_last_unanswered_attempt_says_it_gives_up() {
    let captured = Captured::default();
    let sink = captured.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_writer(move || sink.clone())
        .with_ansi(false)
        .with_max_level(tracing::Level::WARN)
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);

    let spec = BlockSpec::random(1, SerialNumber::parse("LOG-1").unwrap());
    let link = LinkSettings {
        answer_timeout: Duration::from_millis(200),
        sample_timeout: Duration::from_millis(500),
        retries: 2,
    };
    // Every IDENTITY is lost on the way back.
    let (mut board, tap) = tapped_in_process(
        SimDevice::new(spec),
        link,
        Box::new(|payload| payload.first() != Some(&msg::IDENTITY)),
    );
    let err = board.identify().await.unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
    assert!(err.to_string().contains("(3 attempts"), "{err}");
    assert_eq!(tap.requests().len(), 3);

    let log = String::from_utf8(captured.0.lock().unwrap().clone()).unwrap();
    let lines: Vec<&str> = log.lines().filter(|l| l.contains("IDENTIFY")).collect();
    assert_eq!(lines.len(), 3, "{log}");
    assert!(lines[0].contains("no answer, retrying"), "{log}");
    assert!(lines[1].contains("no answer, retrying"), "{log}");
    assert!(
        lines[2].contains("giving up") && !lines[2].contains("retrying"),
        "{log}"
    );
}
