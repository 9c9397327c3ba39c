//! Where driver threads deliver what they observe, without knowing who listens.
//!
//! Drivers never block on a slow consumer: a [`Sink`] either takes the event now or says it
//! dropped it. The server passes a closure ([`FnSink`]) that forwards into its async world, or a
//! bounded `std::sync::mpsc::SyncSender` (non-blocking `try_send`).

use std::sync::mpsc::{SyncSender, TrySendError};

/// What happened to a delivered event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// The consumer took it.
    Delivered,
    /// The consumer was busy; the event was dropped (the driver counts these).
    Dropped,
    /// The consumer is gone; the driver should stop.
    Closed,
}

/// A non-blocking consumer of driver events.
pub trait Sink<T>: Send + 'static {
    /// Hands over one event without blocking.
    fn deliver(&mut self, event: T) -> Delivery;
}

impl<T: Send + 'static> Sink<T> for SyncSender<T> {
    fn deliver(&mut self, event: T) -> Delivery {
        match self.try_send(event) {
            Ok(()) => Delivery::Delivered,
            Err(TrySendError::Full(_)) => Delivery::Dropped,
            Err(TrySendError::Disconnected(_)) => Delivery::Closed,
        }
    }
}

/// A closure as a sink: `FnSink(|event| { tx.try_send(event).ok(); Delivery::Delivered })`.
pub struct FnSink<F>(pub F);

impl<T, F> Sink<T> for FnSink<F>
where
    F: FnMut(T) -> Delivery + Send + 'static,
{
    fn deliver(&mut self, event: T) -> Delivery {
        (self.0)(event)
    }
}
