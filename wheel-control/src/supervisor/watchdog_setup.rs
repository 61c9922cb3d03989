//! Arming step 1, per node: make the ODrive's own watchdog the backstop that needs no
//! firmware.
//!
//! A real ODrive ships with `axis.config.enable_watchdog = false`: if the firmware stalls
//! (a hung process, a kernel stall, a crashed board), the ODrive keeps the last setpoint
//! for ever. So before every arming the supervisor, for each node:
//!
//! 1. asks `Get_Version` (RTR) and looks the firmware + board up in the endpoint tables
//!    ([`crate::odrive_endpoints`]) — an unknown combination is refused, never guessed;
//! 2. writes `watchdog_timeout` (seconds, float) and `enable_watchdog = true` with `RxSdo`;
//! 3. waits [`SDO_SETTLE`] (firmware 0.6.11 confirms a write with a `TxSdo` of its own,
//!    which must not be taken for the read answer), then reads both back and compares.
//!
//! Requests that get no answer are repeated every [`SETUP_RETRY`]; the supervisor's
//! arming timeout bounds the whole sequence. Pure: time comes in, messages go out through
//! a callback, nothing is allocated.

use core::fmt;

use crate::cansimple::{Message, SdoOpcode, Version};
use crate::odrive_endpoints::{self, EndpointTable, MAX_CONFIG_TABLES};
use crate::time::{Duration, Instant};

/// Wait between the writes and the reads (ODrive's own examples wait 10–100 ms).
pub const SDO_SETTLE: Duration = Duration::from_millis(50);
/// Re-request interval for an unanswered `Get_Version` or read.
pub const SETUP_RETRY: Duration = Duration::from_millis(100);

/// What the setup of one node is waiting for (for the fault when it never comes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Awaiting {
    /// The `Get_Version` answer.
    Version,
    /// The `TxSdo` answer to a read of this endpoint.
    Readback {
        /// Endpoint id.
        endpoint: u16,
    },
}

/// Why a node's watchdog could not be set up (latched as `Fault::OdriveSetup`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetupProblem {
    /// The node did not answer within the arming timeout.
    NoAnswer(Awaiting),
    /// No endpoint table for this firmware on this board.
    UnknownFirmware(Version),
    /// A value read back differs from the one written.
    Readback {
        /// Endpoint id.
        endpoint: u16,
        /// Value bytes written.
        wrote: u32,
        /// Value bytes read.
        read: u32,
    },
}

impl fmt::Display for SetupProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SetupProblem::NoAnswer(Awaiting::Version) => f.write_str(
                "no answer to Get_Version within the arming timeout: check that the node is \
                 powered, on the bus at the configured baud rate and node id",
            ),
            SetupProblem::NoAnswer(Awaiting::Readback { endpoint }) => write!(
                f,
                "no TxSdo answer to reading endpoint {endpoint} within the arming timeout \
                 (the ODrive answered Get_Version, so its id table may be wrong)"
            ),
            SetupProblem::UnknownFirmware(v) => write!(
                f,
                "{v}: no endpoint table for this firmware on this board, so the watchdog \
                 cannot be configured over CAN; add its ids from the release's \
                 flat_endpoints.json as [[supervisor.odrive_endpoints]] (or set \
                 supervisor.require_odrive_watchdog = false and configure the watchdog \
                 over USB)"
            ),
            SetupProblem::Readback {
                endpoint,
                wrote,
                read,
            } => write!(
                f,
                "endpoint {endpoint} read back {read:#010x} after writing {wrote:#010x}: the \
                 write did not take (wrong endpoint table, or a read-only endpoint)"
            ),
        }
    }
}

/// How a node's setup ended well.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetupDone {
    /// The watchdog is configured and read back.
    Verified(EndpointTable),
    /// Not configured (`require_odrive_watchdog = false`).
    Skipped,
}

/// Where one node's setup stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Asking `Get_Version` (`None`: not asked yet).
    AskVersion {
        /// When it was last asked.
        asked_at: Option<Instant>,
    },
    /// Writes go out on the next poll.
    Write(EndpointTable),
    /// Writes sent; reads go out once [`SDO_SETTLE`] has passed.
    Settle {
        /// The table in use.
        table: EndpointTable,
        /// When the writes went out.
        written_at: Instant,
    },
    /// Reads sent; collecting the two answers.
    Read {
        /// The table in use.
        table: EndpointTable,
        /// When the reads last went out.
        read_at: Instant,
        /// `watchdog_timeout`, `enable_watchdog` as read.
        got: [Option<u32>; 2],
    },
    /// Finished.
    Done(SetupDone),
    /// Failed (latched by the supervisor).
    Failed(SetupProblem),
}

/// What the setup needs from the supervisor's config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetupParams {
    /// Watchdog timeout to write, µs.
    pub watchdog_us: u64,
    /// Extra endpoint tables from the config (consulted first).
    pub tables: [Option<EndpointTable>; MAX_CONFIG_TABLES],
}

impl SetupParams {
    fn expected(&self) -> [u32; 2] {
        [
            odrive_endpoints::float_value(self.watchdog_us as f32 * 1e-6),
            odrive_endpoints::bool_value(true),
        ]
    }
}

/// The setup of one node (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogSetup {
    stage: Stage,
}

impl WatchdogSetup {
    /// A setup that starts by asking the version.
    pub fn start() -> Self {
        Self {
            stage: Stage::AskVersion { asked_at: None },
        }
    }

    /// A setup that does nothing (watchdog not required).
    pub fn skipped() -> Self {
        Self {
            stage: Stage::Done(SetupDone::Skipped),
        }
    }

    /// Where it stands.
    pub fn stage(&self) -> Stage {
        self.stage
    }

    /// Finished well.
    pub fn done(&self) -> Option<SetupDone> {
        match self.stage {
            Stage::Done(d) => Some(d),
            _ => None,
        }
    }

    /// Failed.
    pub fn failed(&self) -> Option<SetupProblem> {
        match self.stage {
            Stage::Failed(p) => Some(p),
            _ => None,
        }
    }

    /// What it is waiting for, if anything (for the timeout fault).
    pub fn awaiting(&self) -> Option<Awaiting> {
        match self.stage {
            Stage::AskVersion { .. } => Some(Awaiting::Version),
            Stage::Write(t) | Stage::Settle { table: t, .. } => Some(Awaiting::Readback {
                endpoint: t.ids.watchdog_timeout,
            }),
            Stage::Read { table, got, .. } => Some(Awaiting::Readback {
                endpoint: if got[0].is_none() {
                    table.ids.watchdog_timeout
                } else {
                    table.ids.enable_watchdog
                },
            }),
            Stage::Done(_) | Stage::Failed(_) => None,
        }
    }

    /// Sends what is due at `now` through `send`.
    pub fn poll(&mut self, now: Instant, p: &SetupParams, mut send: impl FnMut(Message)) {
        let read = |send: &mut dyn FnMut(Message), endpoint| {
            send(Message::RxSdo {
                opcode: SdoOpcode::Read,
                endpoint,
                value: 0,
            })
        };
        match self.stage {
            Stage::AskVersion { asked_at } => {
                if asked_at.is_none_or(|t| now - t >= SETUP_RETRY) {
                    send(Message::GetVersionRequest);
                    self.stage = Stage::AskVersion {
                        asked_at: Some(now),
                    };
                }
            }
            Stage::Write(table) => {
                let [timeout, enable] = p.expected();
                send(Message::RxSdo {
                    opcode: SdoOpcode::Write,
                    endpoint: table.ids.watchdog_timeout,
                    value: timeout,
                });
                send(Message::RxSdo {
                    opcode: SdoOpcode::Write,
                    endpoint: table.ids.enable_watchdog,
                    value: enable,
                });
                self.stage = Stage::Settle {
                    table,
                    written_at: now,
                };
            }
            Stage::Settle { table, written_at } => {
                if now - written_at >= SDO_SETTLE {
                    read(&mut send, table.ids.watchdog_timeout);
                    read(&mut send, table.ids.enable_watchdog);
                    self.stage = Stage::Read {
                        table,
                        read_at: now,
                        got: [None; 2],
                    };
                }
            }
            Stage::Read {
                table,
                read_at,
                got,
            } => {
                if now - read_at >= SETUP_RETRY {
                    if got[0].is_none() {
                        read(&mut send, table.ids.watchdog_timeout);
                    }
                    if got[1].is_none() {
                        read(&mut send, table.ids.enable_watchdog);
                    }
                    self.stage = Stage::Read {
                        table,
                        read_at: now,
                        got,
                    };
                }
            }
            Stage::Done(_) | Stage::Failed(_) => {}
        }
    }

    /// The node answered `Get_Version`.
    pub fn on_version(&mut self, v: Version, p: &SetupParams) {
        if let Stage::AskVersion { .. } = self.stage {
            self.stage = match odrive_endpoints::lookup(&v, &p.tables) {
                Some(t) => Stage::Write(t),
                None => Stage::Failed(SetupProblem::UnknownFirmware(v)),
            };
        }
    }

    /// The node sent a `TxSdo`. Only answers to our reads count (a 0.6.11 write
    /// confirmation arrives while settling and is ignored).
    pub fn on_tx_sdo(&mut self, endpoint: u16, value: u32, p: &SetupParams) {
        let Stage::Read {
            table,
            read_at,
            mut got,
        } = self.stage
        else {
            return;
        };
        let expected = p.expected();
        let slot = if endpoint == table.ids.watchdog_timeout {
            0
        } else if endpoint == table.ids.enable_watchdog {
            1
        } else {
            return;
        };
        // A bool endpoint answers one byte; ignore the padding.
        let read = if slot == 1 { value & 0xFF } else { value };
        if read != expected[slot] {
            self.stage = Stage::Failed(SetupProblem::Readback {
                endpoint,
                wrote: expected[slot],
                read: value,
            });
            return;
        }
        got[slot] = Some(read);
        self.stage = if got.iter().all(Option::is_some) {
            Stage::Done(SetupDone::Verified(table))
        } else {
            Stage::Read {
                table,
                read_at,
                got,
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::odrive_endpoints::ODRIVE_S1_0_6_11;

    fn params() -> SetupParams {
        SetupParams {
            watchdog_us: 200_000,
            tables: [None; MAX_CONFIG_TABLES],
        }
    }

    fn s1() -> Version {
        Version {
            protocol: 2,
            hw_major: 5,
            hw_minor: 2,
            hw_variant: 0,
            fw_major: 0,
            fw_minor: 6,
            fw_revision: 11,
            fw_unreleased: 0,
        }
    }

    fn polled(s: &mut WatchdogSetup, now_us: u64) -> heapless_list::List {
        let now = Instant::from_micros(now_us);
        let mut out = heapless_list::List::default();
        s.poll(now, &params(), |m| out.push(m));
        out
    }

    mod heapless_list {
        use crate::cansimple::Message;
        #[derive(Default)]
        pub struct List(pub [Option<Message>; 4], pub usize);
        impl List {
            pub fn push(&mut self, m: Message) {
                self.0[self.1] = Some(m);
                self.1 += 1;
            }
            pub fn len(&self) -> usize {
                self.1
            }
        }
    }

    #[test]
    fn version_write_settle_read_verified() {
        let p = params();
        let mut s = WatchdogSetup::start();
        let l = polled(&mut s, 0);
        assert_eq!(l.len(), 1);
        assert_eq!(l.0[0], Some(Message::GetVersionRequest));
        // Not asked again before the retry interval.
        assert_eq!(polled(&mut s, 50_000).len(), 0);
        s.on_version(s1(), &p);
        let l = polled(&mut s, 60_000);
        let ids = ODRIVE_S1_0_6_11.ids;
        assert_eq!(
            l.0[0],
            Some(Message::RxSdo {
                opcode: SdoOpcode::Write,
                endpoint: ids.watchdog_timeout,
                value: 0.2f32.to_bits()
            })
        );
        assert_eq!(
            l.0[1],
            Some(Message::RxSdo {
                opcode: SdoOpcode::Write,
                endpoint: ids.enable_watchdog,
                value: 1
            })
        );
        // A write confirmation while settling is not a readback.
        s.on_tx_sdo(ids.watchdog_timeout, 0, &p);
        assert_eq!(polled(&mut s, 100_000).len(), 0, "still settling");
        assert_eq!(polled(&mut s, 110_000).len(), 2, "reads");
        s.on_tx_sdo(ids.watchdog_timeout, 0.2f32.to_bits(), &p);
        assert_eq!(
            s.awaiting(),
            Some(Awaiting::Readback {
                endpoint: ids.enable_watchdog
            })
        );
        // Only the missing read is repeated.
        assert_eq!(polled(&mut s, 210_000).len(), 1);
        s.on_tx_sdo(ids.enable_watchdog, 1, &p);
        assert_eq!(s.done(), Some(SetupDone::Verified(ODRIVE_S1_0_6_11)));
    }

    #[test]
    fn unknown_firmware_and_readback_mismatch_fail_with_the_values() {
        let p = params();
        let mut s = WatchdogSetup::start();
        polled(&mut s, 0);
        let pro = Version {
            hw_major: 4,
            hw_minor: 4,
            hw_variant: 58,
            ..s1()
        };
        s.on_version(pro, &p);
        assert_eq!(s.failed(), Some(SetupProblem::UnknownFirmware(pro)));

        let mut s = WatchdogSetup::start();
        polled(&mut s, 0);
        s.on_version(s1(), &p);
        polled(&mut s, 0);
        polled(&mut s, SDO_SETTLE.total_micros());
        let id = ODRIVE_S1_0_6_11.ids.watchdog_timeout;
        s.on_tx_sdo(id, 0, &p);
        assert_eq!(
            s.failed(),
            Some(SetupProblem::Readback {
                endpoint: id,
                wrote: 0.2f32.to_bits(),
                read: 0
            })
        );
    }
}
