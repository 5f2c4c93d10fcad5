"""The robot path's fault rows with the sdk backend: the sidecar's hold keeper and the SdkBackend in
front of stand-ins for Spot's services (hw-bridge/spot/tests/spot_fakes.py), no robot reachable."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "hw-bridge" / "spot"), str(ROOT / "hw-bridge" / "spot" / "tests")]
from nighthawk_spot.messages import Holder, Outcome, Release  # noqa: E402
from nighthawk_spot.sidecar import Keys, Sidecar  # noqa: E402
from spot_fakes import Robot, State  # noqa: E402


class Spot:
    """The sidecar with the sdk backend, taking JSON requests as from the graph."""

    def __init__(self, status=State.STATUS_RUNNING):
        self.robot = Robot(status=status)
        self.sidecar = Sidecar(None, Keys.for_robot("spot"), self.robot.backend, rpc_timeout_s=2.0)
        self.sidecar.keeper.OPERATOR_CHECK_S = 0.0

    def send(self, seq, action, hold="run-1", expires=30):
        request = {"seq": seq, "action": action, "hold_id": hold, "expires_in_s": expires}
        return self.sidecar.process(json.dumps(request).encode())

    def close(self):
        self.sidecar.keeper.close()
        self.robot.backend.close()


@pytest.fixture
def spot():
    made = []

    def make(**kwargs):
        made.append(Spot(**kwargs))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_duplicated_reordered_and_replayed_messages_never_hold_after_the_release(spot):
    s = spot()
    outcomes = [s.send(*m).outcome for m in [
        (1, "pause"), (1, "pause"), (2, "renew"), (3, "resume"), (3, "resume"),
        (1, "pause"), (4, "pause"), (5, "renew"),
    ]]
    assert outcomes == [Outcome.HELD, Outcome.STALE, Outcome.RENEWED, Outcome.RELEASED, Outcome.STALE,
                        Outcome.STALE, Outcome.STALE, Outcome.STALE]
    # Reordered: hold run-2's release overtakes its pause.
    assert s.send(2, "resume", hold="run-2").outcome is Outcome.STALE
    assert s.send(1, "pause", hold="run-2").outcome is Outcome.STALE
    assert s.robot.mission.pauses == 1 and s.robot.mission.play_count() == 1
    assert s.sidecar.keeper.state().hold is Holder.NONE


def test_a_human_lease_is_never_taken_and_the_hold_is_unavailable(spot):
    s = spot()
    s.robot.lease.held_by = "tablet:ipad (user operator)"
    ack = s.send(1, "pause")
    assert (ack.ok, ack.outcome) == (False, Outcome.UNAVAILABLE)
    assert "tablet:ipad" in ack.detail
    # Nothing touched the robot: no lease acquired (let alone taken), no pause, no stop command.
    assert s.robot.lease.issued == 0
    assert s.robot.mission.pauses == 0 and s.robot.command.commands == []
    assert s.robot.mission.status == State.STATUS_RUNNING, "the operator's mission runs on"
    assert s.sidecar.keeper.state().hold is Holder.NONE
    s.sidecar.keeper.tick()
    assert s.sidecar.keeper.state().hold is Holder.OPERATOR


def test_an_operator_who_takes_over_during_the_hold_is_never_overridden(spot):
    s = spot()
    assert s.send(1, "pause").outcome is Outcome.HELD
    assert s.robot.mission.pauses == 1
    s.robot.lease.held_by = "tablet:ipad (user operator)"
    s.sidecar.keeper.tick()
    state = s.sidecar.keeper.state()
    assert (state.hold, state.released, state.released_id) == (Holder.OPERATOR, Release.OPERATOR, "run-1")
    assert s.send(2, "resume").outcome is Outcome.STALE
    assert s.robot.mission.play_count() == 0, "never played again over the operator"


def test_the_operator_playing_the_mission_during_the_hold_is_an_intervention(spot):
    s = spot()
    s.send(1, "pause")
    s.robot.mission.status = State.STATUS_RUNNING  # played from the tablet
    s.sidecar.keeper.tick()
    assert s.sidecar.keeper.state().hold is Holder.OPERATOR
    assert s.send(2, "resume").outcome is Outcome.STALE


def test_e_stop_blocks_the_release_with_an_alarm(spot):
    s = spot()
    s.send(1, "pause")
    s.robot.state.estopped = ["hardware"]
    ack = s.send(2, "resume")
    assert ack.outcome is Outcome.RELEASED
    assert s.robot.mission.play_count() == 0
    assert "E-Stop engaged (hardware)" in s.sidecar.keeper.state().alarm


def test_an_unrenewed_hold_expires_on_the_robot(spot):
    s = spot()
    s.send(1, "pause", expires=0.2)
    import time

    time.sleep(0.3)
    s.sidecar.keeper.tick()
    state = s.sidecar.keeper.state()
    assert (state.hold, state.released) == (Holder.NONE, Release.EXPIRED)
    assert s.robot.mission.play_count() == 1, "walked on by the sidecar itself"
