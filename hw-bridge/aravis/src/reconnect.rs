//! Getting a lost camera back without stalling the graph: the attempts run on a thread of their
//! own, because finding a camera that is not there takes Aravis's whole discovery timeout (about
//! a second) and tearing down a dead one waits for its control channel to time out.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::debug;

/// Delays between attempts: doubling from `first` up to `max`, so a camera that is back at once
/// is found quickly and one that is gone for good costs little.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    next: Duration,
    max: Duration,
}

impl Backoff {
    pub fn new(first: Duration, max: Duration) -> Self {
        Self { next: first, max }
    }

    pub fn next_delay(&mut self) -> Duration {
        let delay = self.next;
        self.next = (self.next * 2).min(self.max);
        delay
    }
}

/// Sleeps are cut into slices this long, so a cancelled reconnect ends promptly.
const CANCEL_POLL: Duration = Duration::from_millis(20);

/// Attempts to open something in the background until one succeeds or this is dropped.
pub struct Reconnect<T> {
    opened: Receiver<(T, u32)>,
    cancel: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    since: Instant,
}

impl<T: Send + 'static> Reconnect<T> {
    /// Calls `attempt` now and then after each back-off delay until it returns `Ok`.
    pub fn start<E: std::fmt::Display>(
        mut attempt: impl FnMut() -> Result<T, E> + Send + 'static,
        mut backoff: Backoff,
    ) -> Result<Self, std::io::Error> {
        let (sender, opened) = mpsc::sync_channel(1);
        let cancel = Arc::new(AtomicBool::new(false));
        let cancelled = Arc::clone(&cancel);
        let span = tracing::Span::current();
        let thread = std::thread::Builder::new()
            .name("aravis-reconnect".to_owned())
            .spawn(move || {
                let _span = span.enter();
                let mut attempts = 0u32;
                while !cancelled.load(Ordering::Relaxed) {
                    attempts += 1;
                    match attempt() {
                        Ok(opened) => {
                            // The receiver is gone only when the operator was dropped: nothing
                            // left to hand the camera to.
                            let _ = sender.send((opened, attempts));
                            return;
                        }
                        Err(error) => {
                            let delay = backoff.next_delay();
                            debug!(attempts, retry_in_s = delay.as_secs_f64(), "{error}");
                            let until = Instant::now() + delay;
                            while Instant::now() < until && !cancelled.load(Ordering::Relaxed) {
                                std::thread::sleep(CANCEL_POLL.min(until - Instant::now()));
                            }
                        }
                    }
                }
            })?;
        Ok(Self {
            opened,
            cancel,
            thread: Some(thread),
            since: Instant::now(),
        })
    }

    /// What the attempts opened, once one has succeeded, with the number of attempts it took;
    /// never blocks.
    pub fn poll(&self) -> Option<(T, u32)> {
        self.opened.try_recv().ok()
    }

    /// How long since the reconnect started.
    pub fn elapsed(&self) -> Duration {
        self.since.elapsed()
    }
}

impl<T> Drop for Reconnect<T> {
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
        // Joined so that no half-opened camera outlives its operator (a restarted node could
        // not take control of it); at most one attempt long.
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[test]
    fn the_back_off_doubles_from_half_a_second_to_eight() {
        let mut backoff = Backoff::new(Duration::from_millis(500), Duration::from_secs(8));
        let delays: Vec<f64> = (0..7).map(|_| backoff.next_delay().as_secs_f64()).collect();
        assert_eq!(delays, [0.5, 1.0, 2.0, 4.0, 8.0, 8.0, 8.0]);
    }

    #[test]
    fn attempts_repeat_after_each_delay_until_one_succeeds_without_blocking_the_caller() {
        let calls = Arc::new(AtomicU32::new(0));
        let counted = Arc::clone(&calls);
        let reconnect = Reconnect::start(
            move || {
                if counted.fetch_add(1, Ordering::SeqCst) < 2 {
                    Err("not back yet")
                } else {
                    Ok("camera")
                }
            },
            Backoff::new(Duration::from_millis(40), Duration::from_millis(80)),
        )
        .expect("thread");
        let polled = Instant::now();
        assert!(reconnect.poll().is_none(), "the third attempt comes later");
        assert!(polled.elapsed() < Duration::from_millis(5), "poll blocked");
        let opened = loop {
            if let Some(opened) = reconnect.poll() {
                break opened;
            }
            assert!(reconnect.elapsed() < Duration::from_secs(5), "never opened");
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(opened, ("camera", 3));
        // Two delays, 40 ms then 80 ms, before the third attempt.
        assert!(reconnect.elapsed() >= Duration::from_millis(120));
        assert_eq!(calls.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn dropping_a_reconnect_stops_its_attempts_promptly() {
        let calls = Arc::new(AtomicU32::new(0));
        let counted = Arc::clone(&calls);
        let reconnect = Reconnect::<()>::start(
            move || {
                counted.fetch_add(1, Ordering::SeqCst);
                Err("gone")
            },
            Backoff::new(Duration::from_secs(8), Duration::from_secs(8)),
        )
        .expect("thread");
        std::thread::sleep(Duration::from_millis(50));
        let dropped = Instant::now();
        drop(reconnect);
        assert!(
            dropped.elapsed() < Duration::from_millis(500),
            "drop waited out the delay"
        );
        assert_eq!(calls.load(Ordering::SeqCst), 1);
    }
}
