//! An in-process "camera": a producer (the simulator's renderer running in the same
//! process, or a test) publishes frames into a slot; the firmware loop polls it. Both
//! sides copy into buffers allocated at construction, so publishing and polling never
//! touch the heap. Like a camera driver, a frame not yet polled is overwritten by a
//! newer one.

use std::os::fd::RawFd;
use std::sync::{Arc, Mutex};

use super::{FrameMeta, FrameSource, FrameSourceError, FrameView, admit};
use crate::readiness::Signal;

#[derive(Debug)]
struct Slot {
    buf: Vec<u8>,
    meta: Option<FrameMeta>,
    fresh: bool,
    /// Readable while `fresh` (raised and lowered under the lock); `None` if the kernel
    /// refused an eventfd: the source then has no [`FrameSource::ready_fd`].
    signal: Option<Signal>,
}

/// The producer's handle (cheap to clone).
#[derive(Debug, Clone)]
pub struct FramePublisher {
    slot: Arc<Mutex<Slot>>,
    max_width: u16,
    max_height: u16,
}

/// The consumer side, a [`FrameSource`].
#[derive(Debug)]
pub struct SharedFrameSource {
    slot: Arc<Mutex<Slot>>,
    local: Vec<u8>,
    max_width: u16,
    max_height: u16,
    last_sequence: Option<u64>,
    /// The slot's signal (lives as long as the slot this source keeps alive).
    fd: Option<RawFd>,
}

/// A connected publisher/source pair with buffers for `max_width × max_height` RGB8.
pub fn shared_frames(max_width: u16, max_height: u16) -> (FramePublisher, SharedFrameSource) {
    let cap = max_width as usize * max_height as usize * 3;
    let slot = Arc::new(Mutex::new(Slot {
        buf: vec![0; cap],
        meta: None,
        fresh: false,
        signal: Signal::new().ok(),
    }));
    let fd = slot.lock().unwrap_or_else(|p| p.into_inner()).signal.as_ref().map(Signal::fd);
    (
        FramePublisher {
            slot: slot.clone(),
            max_width,
            max_height,
        },
        SharedFrameSource {
            slot,
            local: vec![0; cap],
            max_width,
            max_height,
            last_sequence: None,
            fd,
        },
    )
}

impl FramePublisher {
    /// Publishes a frame; `rgb` must hold `width * height * 3` bytes.
    pub fn publish(&self, meta: FrameMeta, rgb: &[u8]) -> Result<(), FrameSourceError> {
        admit(&meta, self.max_width, self.max_height, None)?;
        let n = meta.width as usize * meta.height as usize * 3;
        if rgb.len() != n {
            return Err(FrameSourceError::Recording {
                path: "<in-process>".into(),
                what: format!(
                    "published {} bytes for a {}x{} RGB8 frame ({n} expected)",
                    rgb.len(),
                    meta.width,
                    meta.height
                ),
            });
        }
        // A poisoned lock only means a panicking thread held it; the data is plain bytes.
        let mut s = self.slot.lock().unwrap_or_else(|p| p.into_inner());
        s.buf[..n].copy_from_slice(rgb);
        s.meta = Some(meta);
        s.fresh = true;
        if let Some(sig) = &s.signal {
            sig.raise();
        }
        Ok(())
    }
}

impl FrameSource for SharedFrameSource {
    fn poll(&mut self, _now_us: u64) -> Result<Option<FrameView<'_>>, FrameSourceError> {
        let meta = {
            let mut s = self.slot.lock().unwrap_or_else(|p| p.into_inner());
            if !s.fresh {
                return Ok(None);
            }
            s.fresh = false;
            if let Some(sig) = &s.signal {
                sig.lower();
            }
            let Some(meta) = s.meta else { return Ok(None) };
            let n = meta.width as usize * meta.height as usize * 3;
            self.local[..n].copy_from_slice(&s.buf[..n]);
            meta
        };
        admit(&meta, self.max_width, self.max_height, self.last_sequence)?;
        self.last_sequence = Some(meta.sequence);
        let n = meta.width as usize * meta.height as usize * 3;
        Ok(Some(FrameView {
            meta,
            rgb: &self.local[..n],
        }))
    }

    fn ready_fd(&self) -> Option<RawFd> {
        self.fd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_frame_wins_and_is_delivered_once() {
        let (tx, mut rx) = shared_frames(4, 4);
        assert!(rx.poll(0).unwrap().is_none());
        let m = |seq| FrameMeta {
            width: 2,
            height: 1,
            sequence: seq,
            timestamp_us: seq * 10,
        };
        tx.publish(m(1), &[1; 6]).unwrap();
        tx.publish(m(2), &[2; 6]).unwrap();
        let v = rx.poll(0).unwrap().unwrap();
        assert_eq!((v.meta.sequence, v.rgb), (2, &[2u8; 6][..]));
        assert!(rx.poll(0).unwrap().is_none());
        assert!(tx.publish(m(3), &[0; 5]).is_err());
        assert!(matches!(
            tx.publish(
                FrameMeta {
                    width: 5,
                    height: 1,
                    sequence: 4,
                    timestamp_us: 0
                },
                &[0; 15]
            ),
            Err(FrameSourceError::TooLarge { .. })
        ));
        tx.publish(m(1), &[1; 6]).unwrap();
        assert!(matches!(
            rx.poll(0),
            Err(FrameSourceError::SequenceNotIncreasing {
                previous: 2,
                got: 1
            })
        ));
    }
}
