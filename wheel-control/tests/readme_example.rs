//! The README's worked example is what the supervisor sends: `examples/supervisor_loopback.rs`
//! arms three virtual ODrives and drives action 0 at 0.25 m/s; its `Set_Input_Vel` frames
//! must be the three `00D`/`02D`/`04D` lines of the README (and of this crate's README).

#[path = "../examples/supervisor_loopback.rs"]
mod supervisor_loopback;

/// The `ID#DATA` part of every `candump -L` line in `text` whose id ends in `D`
/// (Set_Input_Vel).
fn set_input_vel_frames(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.trim().split_whitespace().nth(2))
        .filter(|f| f.len() == 20 && f.as_bytes()[2] == b'D' && f.as_bytes()[3] == b'#')
        .map(str::to_owned)
        .collect()
}

#[test]
fn loopback_sends_the_readme_frames() {
    let lines = supervisor_loopback::run().expect("the loopback arms and drives");
    let sent = set_input_vel_frames(&lines.join("\n"));
    assert_eq!(
        sent,
        ["00D#6205933F00000000", "02D#0000000000000000", "04D#630593BF00000000"],
        "{lines:?}"
    );
    for readme in ["../README.md", "README.md"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(readme);
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(set_input_vel_frames(&text), sent, "{} shows other frames", path.display());
    }
}
