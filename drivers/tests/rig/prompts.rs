//! The operator prompts: every text `PromptRig` prints is quoted verbatim in `docs/rig.md`
//! ("Operator prompts"), and the angles of tilted positions are printed to 0.0001°.

use nalgebra::Vector3;
use strapcal_drivers::rig::{BlockAxis, Orientation, RateCommand, Rig};

use super::protocol::{angle_between_rad, diagonal_positions};
use crate::prompt_rig;

const RIG_MD: &str = include_str!("../../../docs/rig.md");

/// The "Operator prompts" subsection of docs/rig.md.
fn prompt_section() -> &'static str {
    let start = RIG_MD
        .find("### Operator prompts")
        .expect("docs/rig.md has an Operator prompts section");
    let rest = &RIG_MD[start..];
    let end = rest.find("\n### ").unwrap_or(rest.len());
    &rest[..end]
}

/// The transcript's lines as the terminal shows them: a question ends its line where the
/// operator answers (the transcript holds the prompts only, not the echoed answers).
fn shown_lines(transcript: &str) -> Vec<String> {
    transcript
        .replace("aborts): ", "aborts):\n")
        .replace("abort: ", "abort:\n")
        .lines()
        .map(|l| l.trim_end().to_owned())
        .collect()
}

#[tokio::test]
async fn every_prompt_text_is_quoted_verbatim_in_the_docs() {
    // The examples of the docs: +X up, the first verify position, +10 °/s about Z, stop,
    // an answer that is neither Enter nor abort, and a stop before any position.
    let script = vec!["\n", "\n", "\n", "what?\n", "\n"];
    let (mut rig, operator) = prompt_rig(script);
    rig.position(&Orientation::face_up(BlockAxis::X, true))
        .await
        .unwrap();
    let diagonal = Vector3::new(1.0, 1.0, -1.0).normalize();
    rig.position(&Orientation::from_gravity_dir_block(&diagonal, 0.0).unwrap())
        .await
        .unwrap();
    let rate = RateCommand::new(BlockAxis::Z, 10f64.to_radians()).unwrap();
    rig.rotate(&rate).await.unwrap();
    rig.stop().await.unwrap();
    drop(rig);
    let transcript = operator.await.unwrap();

    // A stop with no position before it, on a rig of its own.
    let (mut first, operator) = prompt_rig(vec!["\n"]);
    first.stop().await.unwrap();
    drop(first);
    let transcript = transcript + &operator.await.unwrap();

    let documented: Vec<&str> = prompt_section().lines().map(str::trim_end).collect();
    for line in shown_lines(&transcript) {
        assert!(
            documented.contains(&line.as_str()),
            "docs/rig.md \"Operator prompts\" lacks the line\n{line}\n(transcript:\n{transcript})"
        );
    }
    for kind in [
        "Position the block",
        "Set the table turning at",
        "Stop the table.",
    ] {
        assert!(transcript.contains(kind), "{kind:?} in {transcript}");
    }
}

/// The (roll, pitch, yaw) printed in a "Position the block" prompt, as written.
fn printed_angles(prompt: &str) -> [String; 3] {
    ["(roll ", ", pitch ", ", yaw "].map(|label| {
        let start = prompt.find(label).expect(label) + label.len();
        let len = prompt[start..].find('°').expect("°");
        prompt[start..start + len].to_owned()
    })
}

#[tokio::test]
async fn tilted_positions_are_prompted_to_a_ten_thousandth_of_a_degree() {
    let positions = diagonal_positions();
    let (mut rig, operator) = prompt_rig(vec!["\n"; positions.len()]);
    for o in &positions {
        rig.move_to(o).await.unwrap();
    }
    drop(rig);
    let transcript = operator.await.unwrap();
    let prompts: Vec<String> = shown_lines(&transcript)
        .into_iter()
        .filter(|l| l.starts_with("Position the block"))
        .collect();
    assert_eq!(prompts.len(), positions.len());
    for (o, prompt) in positions.iter().zip(&prompts) {
        let [roll, pitch, yaw] = printed_angles(prompt);
        let (r, p, y) = o.euler_zyx_deg();
        for (text, exact) in [(&roll, r), (&pitch, p), (&yaw, y)] {
            let printed: f64 = text.parse().unwrap();
            assert!(
                (printed - exact).abs() <= 0.5e-4 + 1e-12,
                "{text}° for {exact}° in {prompt}"
            );
        }
        let back = Orientation::from_euler_zyx_deg(
            roll.parse().unwrap(),
            pitch.parse().unwrap(),
            yaw.parse().unwrap(),
        )
        .unwrap();
        let off_deg = angle_between_rad(&back, o).to_degrees();
        assert!(off_deg < 1e-4, "off by {off_deg:e}° from {prompt}");
    }
}
