//! [`FirstAnswer`]: two rigs asked the same thing at once; whichever answers first wins.
//!
//! For operator prompts in two places — the terminal and the station's browser panel — so
//! that the operator can confirm where they stand. The loser's wait is dropped (a prompt
//! rig's question is simply no longer waited on).
//!
//! ```text
//!   a: Ok / Aborted / Nack ...      → that answer, b's wait dropped
//!   a: Disconnected (input closed)  → b's answer (a terminal that is not there does not
//!                                     end the run); both disconnected → a's error
//! ```

use async_trait::async_trait;

use super::{Orientation, RateCommand, Rig};
use crate::{ErrorKind, Result};

/// `a` and `b` asked every command at once; the first real answer is the answer.
#[derive(Debug)]
pub struct FirstAnswer<A, B> {
    a: A,
    b: B,
}

impl<A: Rig, B: Rig> FirstAnswer<A, B> {
    /// Races `a` against `b`.
    pub fn new(a: A, b: B) -> Self {
        Self { a, b }
    }
}

/// The first of `a` and `b` to finish with anything but `Disconnected`; if one side is
/// disconnected, the other side's answer; both disconnected: `a`'s error.
async fn first(
    a: impl Future<Output = Result<()>>,
    b: impl Future<Output = Result<()>>,
) -> Result<()> {
    let disconnected = |r: &Result<()>| matches!(r, Err(e) if e.kind() == ErrorKind::Disconnected);
    tokio::pin!(a, b);
    tokio::select! {
        ra = &mut a => match ra {
            ra if disconnected(&ra) => match b.await {
                rb if disconnected(&rb) => ra,
                rb => rb,
            },
            ra => ra,
        },
        rb = &mut b => match rb {
            rb if disconnected(&rb) => a.await,
            rb => rb,
        },
    }
}

#[async_trait]
impl<A: Rig, B: Rig> Rig for FirstAnswer<A, B> {
    async fn move_to(&mut self, orientation: &Orientation) -> Result<()> {
        first(self.a.move_to(orientation), self.b.move_to(orientation)).await
    }

    async fn set_rate(&mut self, command: &RateCommand) -> Result<()> {
        first(self.a.set_rate(command), self.b.set_rate(command)).await
    }

    async fn stop(&mut self) -> Result<()> {
        first(self.a.stop(), self.b.stop()).await
    }

    async fn wait_settled(&mut self) -> Result<()> {
        first(self.a.wait_settled(), self.b.wait_settled()).await
    }

    fn describe(&self) -> String {
        format!("{} or {}", self.a.describe(), self.b.describe())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::PromptRig;
    use tokio::io::{AsyncWriteExt, BufReader};

    fn prompt(
        name: &str,
    ) -> (
        PromptRig<BufReader<tokio::io::DuplexStream>, tokio::io::Sink>,
        tokio::io::DuplexStream,
    ) {
        let (answers, operator) = tokio::io::duplex(256);
        (
            PromptRig::new(BufReader::new(answers), tokio::io::sink(), name),
            operator,
        )
    }

    #[tokio::test]
    async fn whichever_answers_first_wins() {
        let (a, _a_operator) = prompt("a");
        let (b, mut b_operator) = prompt("b");
        let mut rig = FirstAnswer::new(a, b);
        b_operator.write_all(b"\n").await.unwrap();
        rig.move_to(&Orientation::z_up_x_north()).await.unwrap();
        // b aborts the next question while a stays silent.
        b_operator.write_all(b"a\n").await.unwrap();
        let err = rig.stop().await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Aborted);
        assert!(err.to_string().contains("b: operator aborted"), "{err}");
    }

    #[tokio::test]
    async fn a_closed_terminal_leaves_the_other_side_to_answer() {
        let (a, a_operator) = prompt("a");
        drop(a_operator);
        let (b, mut b_operator) = prompt("b");
        let mut rig = FirstAnswer::new(a, b);
        b_operator.write_all(b"\n").await.unwrap();
        rig.move_to(&Orientation::z_up_x_north()).await.unwrap();
        drop(b_operator);
        let err = rig.move_to(&Orientation::z_up_x_north()).await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Disconnected);
        assert!(
            err.to_string().contains(": a: operator input closed"),
            "{err}"
        );
    }
}
