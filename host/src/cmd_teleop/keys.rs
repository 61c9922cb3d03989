//! `omnidrive teleop --keys`: single-key driving in a raw terminal (no Enter).
//!
//! ```text
//! w a s d / arrows   one 0.1 m step north / west / south / east (held key: the terminal's
//!                    auto-repeat sends it again; the firmware's deadman stops the robot
//!                    when the key is released)
//! space              stop          r  arm        t  mode teleop    c  clear fault
//! e / Esc            E-STOP (latches until clear + arm)
//! q / Ctrl-C         quit (sends stop first)
//! ```
//!
//! The key → command map is a pure function ([`key_action`]) so it is tested without a
//! terminal; [`RawTerminal`] restores the terminal on every exit path (drop).

use std::time::Duration;

use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use crossterm::terminal;
use omnidrive_wheel_control::protocol::firmware::{FwMessage, MAX_ACTION, Mode};

/// What one key press does.
#[derive(Debug, Clone, PartialEq)]
pub enum KeyAction {
    /// Send this firmware message.
    Send(FwMessage),
    /// Stop the robot and leave.
    Quit,
    /// Not a teleop key.
    Ignore,
}

/// Maps a key event to its command (see the module docs). Key releases are ignored
/// (terminals that report them would otherwise send every command twice).
pub fn key_action(k: &KeyEvent) -> KeyAction {
    if k.kind == KeyEventKind::Release {
        return KeyAction::Ignore;
    }
    let ctrl = k.modifiers.contains(KeyModifiers::CONTROL);
    let send = KeyAction::Send;
    match k.code {
        KeyCode::Char('c') if ctrl => KeyAction::Quit,
        KeyCode::Char('q') | KeyCode::Char('Q') => KeyAction::Quit,
        KeyCode::Esc | KeyCode::Char('e') | KeyCode::Char('E') => send(FwMessage::Estop),
        KeyCode::Char('d') | KeyCode::Char('D') | KeyCode::Right => send(FwMessage::TeleopAction(0)),
        KeyCode::Char('a') | KeyCode::Char('A') | KeyCode::Left => send(FwMessage::TeleopAction(1)),
        KeyCode::Char('w') | KeyCode::Char('W') | KeyCode::Up => send(FwMessage::TeleopAction(2)),
        KeyCode::Char('s') | KeyCode::Char('S') | KeyCode::Down => send(FwMessage::TeleopAction(3)),
        KeyCode::Char(' ') => send(FwMessage::TeleopAction(MAX_ACTION)),
        KeyCode::Char('r') | KeyCode::Char('R') => send(FwMessage::Arm),
        KeyCode::Char('t') | KeyCode::Char('T') => send(FwMessage::SetMode(Mode::Teleop)),
        KeyCode::Char('c') | KeyCode::Char('C') => send(FwMessage::ClearFault),
        _ => KeyAction::Ignore,
    }
}

/// Raw mode for as long as it lives.
pub struct RawTerminal;

impl RawTerminal {
    /// Switches the terminal to raw mode; fails (with the reason) when stdin is not a
    /// terminal, e.g. in a pipe: use `--script` or the line mode there.
    pub fn enable() -> anyhow::Result<Self> {
        terminal::enable_raw_mode().map_err(|e| {
            anyhow::anyhow!("--keys needs an interactive terminal ({e}); use --script or type commands without --keys")
        })?;
        Ok(RawTerminal)
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        let _ = terminal::disable_raw_mode();
    }
}

/// Reads keys until quit, handing each command to `send`. Lines are written with `\r\n`
/// (raw mode does not translate newlines).
pub fn run(mut send: impl FnMut(&FwMessage) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let _raw = RawTerminal::enable()?;
    eprint!("keys: w a s d / arrows step, space stop, r arm, t teleop mode, c clear, e/Esc E-STOP, q quit\r\n");
    loop {
        if !event::poll(Duration::from_millis(100))? {
            continue;
        }
        let Event::Key(k) = event::read()? else { continue };
        match key_action(&k) {
            KeyAction::Send(m) => send(&m)?,
            KeyAction::Quit => break,
            KeyAction::Ignore => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::KeyEventState;

    fn key(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    #[test]
    fn wasd_and_arrows_are_the_four_actions() {
        for (c, arrow, a) in [('d', KeyCode::Right, 0), ('a', KeyCode::Left, 1), ('w', KeyCode::Up, 2), ('s', KeyCode::Down, 3)] {
            assert_eq!(key_action(&key(KeyCode::Char(c))), KeyAction::Send(FwMessage::TeleopAction(a)));
            assert_eq!(key_action(&key(arrow)), KeyAction::Send(FwMessage::TeleopAction(a)));
        }
        assert_eq!(key_action(&key(KeyCode::Char(' '))), KeyAction::Send(FwMessage::TeleopAction(MAX_ACTION)));
    }

    #[test]
    fn estop_quit_and_releases() {
        assert_eq!(key_action(&key(KeyCode::Esc)), KeyAction::Send(FwMessage::Estop));
        assert_eq!(key_action(&key(KeyCode::Char('e'))), KeyAction::Send(FwMessage::Estop));
        assert_eq!(key_action(&key(KeyCode::Char('q'))), KeyAction::Quit);
        assert_eq!(key_action(&KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)), KeyAction::Quit);
        assert_eq!(key_action(&key(KeyCode::Char('c'))), KeyAction::Send(FwMessage::ClearFault));
        let release = KeyEvent { kind: KeyEventKind::Release, state: KeyEventState::NONE, ..key(KeyCode::Char('w')) };
        assert_eq!(key_action(&release), KeyAction::Ignore);
        assert_eq!(key_action(&key(KeyCode::Char('x'))), KeyAction::Ignore);
    }
}
