//! The CAN bus abstraction the virtual motor controllers talk through: a small trait
//! (SocketCAN implements it in the HIL crate) and an in-process broadcast bus for
//! unit tests, where every frame sent by one endpoint is received by all others, in
//! order, like a real bus.
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

use omnidrive_wheel_control::protocol::CanFrame;

/// Errors of a bus endpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The receive queue of some endpoint is full (a stuck reader).
    #[error("CAN bus queue full ({0} frames): an endpoint is not reading")]
    QueueFull(usize),
    /// The bus is gone (poisoned lock).
    #[error("CAN bus is closed")]
    Closed,
}

/// One endpoint on a CAN bus.
pub trait CanBus {
    /// Puts a frame on the bus.
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError>;
    /// Takes the next received frame, if any (never blocks).
    fn recv(&mut self) -> Result<Option<CanFrame>, BusError>;
}

#[derive(Debug, Default)]
struct Hub {
    queues: Vec<VecDeque<CanFrame>>,
}

/// An in-process CAN bus; make endpoints with [`InProcBus::endpoint`].
#[derive(Debug, Clone, Default)]
pub struct InProcBus {
    hub: Arc<Mutex<Hub>>,
    capacity: usize,
}

/// An endpoint of an [`InProcBus`].
#[derive(Debug, Clone)]
pub struct InProcEndpoint {
    hub: Arc<Mutex<Hub>>,
    index: usize,
    capacity: usize,
}

impl InProcBus {
    /// A bus whose endpoints queue up to 4096 frames each.
    pub fn new() -> InProcBus {
        InProcBus {
            hub: Arc::default(),
            capacity: 4096,
        }
    }
    /// A new endpoint; it receives frames sent after its creation by the others.
    pub fn endpoint(&self) -> InProcEndpoint {
        let mut h = self.hub.lock().unwrap_or_else(|p| p.into_inner());
        h.queues.push(VecDeque::new());
        InProcEndpoint {
            hub: self.hub.clone(),
            index: h.queues.len() - 1,
            capacity: self.capacity,
        }
    }
}

impl CanBus for InProcEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let mut h = self.hub.lock().map_err(|_| BusError::Closed)?;
        for (i, q) in h.queues.iter_mut().enumerate() {
            if i == self.index {
                continue;
            }
            if q.len() >= self.capacity {
                return Err(BusError::QueueFull(self.capacity));
            }
            q.push_back(*frame);
        }
        Ok(())
    }
    fn recv(&mut self) -> Result<Option<CanFrame>, BusError> {
        let mut h = self.hub.lock().map_err(|_| BusError::Closed)?;
        Ok(h.queues[self.index].pop_front())
    }
}
