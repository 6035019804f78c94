//! What the `strapcal` binary prints for a person (issue #9 part 5): no colour escapes when
//! stderr is not a terminal, tables whose columns line up for channel names longer than 8
//! characters, and a plain warning when the block's NVM does not hold the current set.
//! Real child processes, a real SQLite file; the simulated block on the direct transport
//! (what is printed does not depend on the transport, and the pty path is tested elsewhere).

use std::path::Path;
use std::process::{Command, Output};

use strapcal_drivers::mock::BlockSpec;

use crate::support::block;

fn strapcal() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_strapcal"));
    command.env_remove("NO_COLOR");
    command
}

fn run(command: &mut Command) -> (Output, String, String) {
    let out = command.output().expect("strapcal runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, stdout, stderr)
}

/// Asserts that every line after the header starts each column where the header starts its
/// label (labels found left to right); an empty last cell is allowed.
fn assert_columns_line_up(table: &[&str], labels: &[&str]) {
    let header = table[0];
    let mut starts = Vec::new();
    let mut from = 0;
    for label in labels {
        let at = from
            + header[from..]
                .find(label)
                .unwrap_or_else(|| panic!("no {label:?} in header {header:?}"));
        starts.push(header[..at].chars().count());
        from = at + label.len();
    }
    let text = table.join("\n");
    for line in &table[1..] {
        let chars: Vec<char> = line.chars().collect();
        for (&start, label) in starts.iter().zip(labels).skip(1) {
            if chars.len() <= start && Some(label) == labels.last() {
                continue;
            }
            assert!(
                chars.len() > start && chars[start - 1] == ' ' && chars[start] != ' ',
                "column {label:?} does not start at {start} in {line:?}:\n{text}"
            );
        }
    }
}

/// The lines of `text` from the one starting with `header` (trimmed) on, `rows` more.
fn table_at<'a>(text: &'a str, header: &str, rows: usize) -> Vec<&'a str> {
    let lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.trim_start().starts_with(header))
        .unwrap_or_else(|| panic!("no table starting {header:?} in:\n{text}"));
    lines[at..=at + rows].to_vec()
}

/// `spec` written as block TOML to `dir/file`.
fn write_block(dir: &Path, file: &str, spec: &BlockSpec) -> std::path::PathBuf {
    let path = dir.join(file);
    std::fs::write(&path, spec.to_toml()).unwrap();
    path
}

#[test]
fn tables_line_up_colour_stays_off_a_pipe_and_a_bad_nvm_is_plain() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("station.db");
    // A seeded block whose channel names are 15 characters long.
    let mut spec = block(95);
    for c in &mut spec.channels {
        c.name = format!("{}_channel_long", c.name);
    }
    let good = write_block(dir.path(), "good.toml", &spec);
    let (out, stdout, stderr) = run(strapcal()
        .args([
            "calibrate",
            "--mock",
            "--mock-transport",
            "direct",
            "--quiet",
            "--block",
        ])
        .arg(&good)
        .arg("--db")
        .arg(&db));
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert_columns_line_up(
        &table_at(&stdout, "chan", 8),
        &["chan", "offset [µV]", "u [µV]", "gain − 1 [ppm]", "u [ppm]"],
    );
    assert!(stdout.contains("nvm: new"), "{stdout}");

    // The same block again, every NVM write corrupted: neither the set nor the restore
    // verifies. The run's warning goes to stderr, a pipe here: no ANSI escapes.
    spec.faults.nvm_offset_corruption_v = Some(1e-6);
    let bad = write_block(dir.path(), "bad.toml", &spec);
    let (out, stdout, stderr) = run(strapcal()
        .args([
            "calibrate",
            "--mock",
            "--mock-transport",
            "direct",
            "--quiet",
            "--block",
        ])
        .arg(&bad)
        .arg("--db")
        .arg(&db));
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("WARN") && stderr.contains("run did not pass"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("\x1b["),
        "ANSI escapes on a pipe: {stderr:?}"
    );
    assert!(stdout.contains("nvm: UNVERIFIED"), "{stdout}");

    let serial = spec.serial.as_str();
    let (out, stdout, stderr) = run(strapcal()
        .args(["coefficients", serial, "--format", "table", "--db"])
        .arg(&db));
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("WARNING: the block's NVM does not hold this set")
            && stdout.contains("unverified"),
        "{stdout}"
    );
    assert_columns_line_up(
        &table_at(&stdout, "index", 8),
        &["index", "name", "offset_v", "offset_u_v", "gain", "gain_u"],
    );
    assert!(!stdout.contains("\x1b[") && !stderr.contains("\x1b["));

    let (out, stdout, _) = run(strapcal().args(["coefficients", serial, "--db"]).arg(&db));
    assert!(out.status.success());
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(json["nvm"]["state"], "unverified");
    assert_eq!(json["nvm"]["holds_current_set"], false);

    let (out, stdout, _) = run(strapcal().args(["history", serial, "--db"]).arg(&db));
    assert!(out.status.success());
    let table = table_at(&stdout, "run", 2);
    assert_columns_line_up(
        &table,
        &["run", "procedure", "started", "status", "nvm", "reason"],
    );
    assert!(
        table[1].contains("failed") && table[1].contains("unverified"),
        "{stdout}"
    );
    assert!(
        table[2].contains("passed") && table[2].contains("new"),
        "{stdout}"
    );
}
