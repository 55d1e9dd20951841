//! Printing: text for people, JSON for programs, and a broken pipe is not an error.

use serde::Serialize;
use std::io::Write;

/// Prints `value` as one line of JSON.
pub fn json<T: Serialize>(value: &T) -> anyhow::Result<()> {
    let mut s = serde_json::to_string(value)?;
    s.push('\n');
    text(&s)
}

/// Prints one line of JSON per item, then one for the summary (JSON Lines).
pub fn json_lines<T: Serialize, S: Serialize>(items: &[T], summary: &S) -> anyhow::Result<()> {
    let mut s = String::new();
    for item in items {
        s += &serde_json::to_string(item)?;
        s.push('\n');
    }
    s += &serde_json::to_string(summary)?;
    s.push('\n');
    text(&s)
}

/// Prints text as given.
pub fn text(s: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(s.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// Whether the error is stdout closed early (`vservo … | head`), which ends the job quietly.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
}

/// A matrix as aligned rows.
pub fn matrix<const R: usize, const C: usize>(m: &[[f64; C]; R]) -> String {
    let mut s = String::new();
    for row in m {
        let cells: Vec<String> = row
            .iter()
            .map(|v| format!("{:>12.6}", if v.abs() < 5e-16 { 0.0 } else { *v }))
            .collect();
        s.push_str(&cells.join(" "));
        s.push('\n');
    }
    s
}

/// A line above the progress bar, or on stderr when there is no terminal to draw the bar on
/// (indicatif drops `println` on a hidden bar, so a log file would miss it).
pub fn say(pb: &indicatif::ProgressBar, line: String) {
    if pb.is_hidden() {
        eprintln!("{line}");
    } else {
        pb.println(line);
    }
}
