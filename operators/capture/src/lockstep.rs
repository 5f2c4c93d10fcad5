//! The lockstep clock of a frame source: the next frame goes once the graph has answered the
//! last one (its score or control names that frame, or a later one), or after a timeout, so a
//! stalled consumer cannot freeze the camera for good.

use std::time::{Duration, Instant};

pub(crate) struct LockstepClock {
    timeout: Duration,
    /// The seq of the frame the graph must answer before the next one goes.
    awaiting: Option<u64>,
    last_sent: Instant,
    stalls: u64,
}

impl LockstepClock {
    pub(crate) fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            awaiting: None,
            last_sent: Instant::now(),
            stalls: 0,
        }
    }

    pub(crate) fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Frame `seq` went out; the next one waits for its answer.
    pub(crate) fn sent(&mut self, seq: u64) {
        self.awaiting = Some(seq);
        self.last_sent = Instant::now();
    }

    /// An answer naming frame `frame_seq` arrived: whether the next frame may go now.
    pub(crate) fn answered(&mut self, frame_seq: u64) -> bool {
        if self.awaiting.is_some_and(|awaited| frame_seq >= awaited) {
            self.awaiting = None;
            return true;
        }
        false
    }

    /// On a timer tick: the frame whose answer is overdue, if any. It counts as a stall and the
    /// next frame may go.
    pub(crate) fn overdue(&mut self) -> Option<u64> {
        let awaited = self.awaiting?;
        if self.last_sent.elapsed() <= self.timeout {
            return None;
        }
        self.stalls += 1;
        self.awaiting = None;
        Some(awaited)
    }

    pub(crate) fn stalls(&self) -> u64 {
        self.stalls
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_next_frame_waits_for_an_answer_to_the_last_or_the_timeout() {
        let mut clock = LockstepClock::new(Duration::from_millis(20));
        assert!(!clock.answered(0), "nothing sent, nothing to answer");
        clock.sent(5);
        assert!(
            !clock.answered(4),
            "an answer to an older frame does not count"
        );
        assert_eq!(clock.overdue(), None);
        assert!(clock.answered(6), "a later frame answers it too");
        assert!(!clock.answered(6), "answered once");
        clock.sent(7);
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(clock.overdue(), Some(7));
        assert_eq!(clock.overdue(), None, "a stall is counted once");
        assert_eq!(clock.stalls(), 1);
    }
}
