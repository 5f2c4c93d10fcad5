"""The hold keeper's rules, on a clock the tests move: owner, id, sequence, deadline, release checks."""

import threading

import pytest

from nighthawk_spot.backends import Outcome as BackendOutcome
from nighthawk_spot.holds import HoldKeeper
from nighthawk_spot.messages import Action, Holder, Outcome, Release, Request


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Backend:
    name = "test"

    def __init__(self):
        self.calls: list[str] = []
        self.operator_says: str | None = None
        self.blocker: str | None = None
        self.hang = threading.Event()  # set: pause() hangs until released
        self.unhang = threading.Event()

    def pause(self):
        self.calls.append("pause")
        if self.hang.is_set():
            self.unhang.wait(10)
        return BackendOutcome(True, "paused")

    def resume(self):
        self.calls.append("resume")
        return BackendOutcome(True, "resumed")

    def operator(self):
        return self.operator_says

    def release_blocker(self):
        return self.blocker

    def close(self):
        pass


@pytest.fixture
def world():
    clock, backend, states = Clock(), Backend(), []
    keeper = HoldKeeper(backend, states.append, max_hold_s=60, rpc_timeout_s=0.5, clock=clock)
    keeper.OPERATOR_CHECK_S = 0.0
    yield clock, backend, keeper, states
    backend.unhang.set()
    keeper.close()


def req(seq, action, hold="run-1", expires=10.0):
    return Request(seq, action, "", hold, None if action is Action.RESUME else expires)


def test_a_hold_is_taken_renewed_and_released(world):
    clock, backend, keeper, states = world
    assert keeper.handle(req(1, Action.PAUSE)).outcome is Outcome.HELD
    assert keeper.state().hold is Holder.NIGHTHAWK and keeper.state().expires_in_s == pytest.approx(10)
    clock.now += 8
    assert keeper.handle(req(2, Action.RENEW, expires=10)).outcome is Outcome.RENEWED
    clock.now += 8
    keeper.tick()
    assert keeper.state().hold is Holder.NIGHTHAWK, "renewed: not expired"
    answer = keeper.handle(req(3, Action.RESUME))
    assert (answer.ok, answer.outcome) == (True, Outcome.RELEASED)
    state = keeper.state()
    assert (state.hold, state.released, state.released_id, state.alarm) == (Holder.NONE, Release.RESUME, "run-1", None)
    assert backend.calls == ["pause", "resume"]
    assert states[-1] == state, "every change is published"


def test_an_unrenewed_hold_expires_with_an_alarm(world):
    clock, backend, keeper, _ = world
    keeper.handle(req(1, Action.PAUSE, expires=5))
    clock.now += 4.9
    keeper.tick()
    assert backend.calls == ["pause"]
    clock.now += 0.2
    keeper.tick()
    state = keeper.state()
    assert (state.hold, state.released) == (Holder.NONE, Release.EXPIRED)
    assert "expired unrenewed" in state.alarm
    assert backend.calls == ["pause", "resume"]


def test_no_request_holds_longer_than_max_hold(world):
    clock, _, keeper, _ = world
    keeper.handle(req(1, Action.PAUSE, expires=1e9))
    assert keeper.state().expires_in_s == pytest.approx(60)


@pytest.mark.parametrize(
    "sequence",
    [
        # duplicated
        [(1, Action.PAUSE), (1, Action.PAUSE), (2, Action.RESUME), (2, Action.RESUME)],
        # reordered: the release overtakes the pause
        [(2, Action.RESUME), (1, Action.PAUSE)],
        # replayed after the release, with new seqs and old
        [(1, Action.PAUSE), (2, Action.RESUME), (1, Action.PAUSE), (3, Action.PAUSE), (4, Action.RENEW)],
    ],
)
def test_never_a_hold_after_its_release(world, sequence):
    _, backend, keeper, _ = world
    answers = [keeper.handle(req(seq, action)) for seq, action in sequence]
    released = False
    for (seq, action), answer in zip(sequence, answers):
        if released:
            assert answer.outcome in (Outcome.STALE, Outcome.RELEASED), (seq, action, answer)
        released |= answer.outcome is Outcome.RELEASED or action is Action.RESUME
    assert keeper.state().hold is not Holder.NIGHTHAWK
    assert backend.calls.count("pause") <= 1


def test_a_hold_of_a_restarted_graph_takes_over_without_walking(world):
    _, backend, keeper, _ = world
    keeper.handle(req(1, Action.PAUSE, hold="dead-3"))
    answer = keeper.handle(req(1, Action.PAUSE, hold="new-1"))
    assert answer.outcome is Outcome.HELD and "took over" in answer.detail
    assert keeper.handle(req(5, Action.RESUME, hold="dead-3")).outcome is Outcome.STALE
    assert keeper.state().hold_id == "new-1"
    assert backend.calls == ["pause"]


def test_the_operator_makes_the_hold_unavailable(world):
    _, backend, keeper, _ = world
    backend.operator_says = "a human holds the lease"
    answer = keeper.handle(req(1, Action.PAUSE))
    assert (answer.ok, answer.outcome, answer.detail) == (False, Outcome.UNAVAILABLE, "a human holds the lease")
    assert backend.calls == []


def test_an_operator_who_intervenes_keeps_the_robot(world):
    _, backend, keeper, _ = world
    keeper.handle(req(1, Action.PAUSE))
    backend.operator_says = "the operator paused the mission"
    keeper.tick()
    state = keeper.state()
    assert (state.hold, state.released, state.released_id) == (Holder.OPERATOR, Release.OPERATOR, "run-1")
    assert keeper.handle(req(2, Action.RESUME)).outcome is Outcome.STALE
    assert keeper.handle(req(3, Action.PAUSE, hold="run-2")).outcome is Outcome.UNAVAILABLE
    assert backend.calls == ["pause"], "never resumed: the pause is the operator's now"
    backend.operator_says = None
    keeper.tick()
    assert keeper.state().hold is Holder.NONE


def test_a_release_with_e_stop_engaged_does_not_walk(world):
    _, backend, keeper, _ = world
    keeper.handle(req(1, Action.PAUSE))
    backend.blocker = "E-Stop engaged (hardware)"
    answer = keeper.handle(req(2, Action.RESUME))
    assert answer.outcome is Outcome.RELEASED
    assert backend.calls == ["pause"]
    assert "not walked on: E-Stop engaged" in keeper.state().alarm


def test_a_hung_call_fails_in_bounded_time_and_expiry_still_releases(world):
    clock, backend, keeper, _ = world
    backend.hang.set()
    answer = keeper.handle(req(1, Action.PAUSE))
    assert (answer.ok, answer.outcome) == (False, Outcome.FAILED)
    assert "did not return within 0.5 s" in answer.detail
    backend.hang.clear()
    keeper.handle(req(1, Action.PAUSE, hold="run-2"))
    clock.now += 11
    keeper.tick()
    assert keeper.state().released is Release.EXPIRED
