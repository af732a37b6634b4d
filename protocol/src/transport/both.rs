//! Two learner ports as one: local actors over iceoryx2 and remote ones over zenoh in the same
//! run. Weights and control go out on both; messages come in from either, each transport's
//! per-actor order kept (an actor is on one transport).

use std::time::{Duration, Instant};

use super::{Delivery, LearnerPort, Received, TransportError};
use crate::control::Control;
use crate::header::MessageHeader;
use crate::weights::WeightsInfo;

/// How long a receive waits on the first port before looking at the second again. Short: the
/// first port blocks properly, the second is polled between its waits.
const SLICE: Duration = Duration::from_millis(2);

/// A learner port that serves the actors of `first` and `second` together.
pub struct Both<A, B> {
    first: A,
    second: B,
    /// Which port was read first last time (alternated, so neither starves).
    turn: bool,
}

impl<A: LearnerPort, B: LearnerPort> Both<A, B> {
    /// The two ports as one.
    pub fn new(first: A, second: B) -> Self {
        Self {
            first,
            second,
            turn: false,
        }
    }
}

/// A message from either port.
pub enum EitherReceived<A, B> {
    /// From the first port.
    First(A),
    /// From the second port.
    Second(B),
}

impl<A: Received, B: Received> Received for EitherReceived<A, B> {
    fn header(&self) -> &MessageHeader {
        match self {
            Self::First(m) => m.header(),
            Self::Second(m) => m.header(),
        }
    }

    fn payload(&self) -> &[u8] {
        match self {
            Self::First(m) => m.payload(),
            Self::Second(m) => m.payload(),
        }
    }
}

fn combine(a: Delivery, b: Delivery) -> Delivery {
    let count = |d: Delivery| match d {
        Delivery::Delivered { receivers } => receivers,
        Delivery::NoReceiver => 0,
    };
    Delivery::from_count(count(a) + count(b))
}

impl<A: LearnerPort, B: LearnerPort> LearnerPort for Both<A, B> {
    type Received = EitherReceived<A::Received, B::Received>;

    fn publish_weights(
        &mut self,
        info: WeightsInfo,
        params: &[f32],
        restore: &[u8],
    ) -> Result<Delivery, TransportError> {
        let a = self.first.publish_weights(info, params, restore)?;
        let b = self.second.publish_weights(info, params, restore)?;
        Ok(combine(a, b))
    }

    fn broadcast(&mut self, control: &Control) -> Result<Delivery, TransportError> {
        let a = self.first.broadcast(control)?;
        let b = self.second.broadcast(control)?;
        Ok(combine(a, b))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Self::Received>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.turn = !self.turn;
            // Whatever is already there, from either side (alternating which goes first).
            let ready = if self.turn {
                match self.first.recv(Duration::ZERO)? {
                    Some(m) => Some(EitherReceived::First(m)),
                    None => self
                        .second
                        .recv(Duration::ZERO)?
                        .map(EitherReceived::Second),
                }
            } else {
                match self.second.recv(Duration::ZERO)? {
                    Some(m) => Some(EitherReceived::Second(m)),
                    None => self.first.recv(Duration::ZERO)?.map(EitherReceived::First),
                }
            };
            if ready.is_some() {
                return Ok(ready);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Block on the first for a slice, then look at both again.
            if let Some(m) = self.first.recv((deadline - now).min(SLICE))? {
                return Ok(Some(EitherReceived::First(m)));
            }
        }
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        self.first.maintain()?;
        self.second.maintain()
    }
}
