"""The sdk backend against stand-ins for the SDK's clients (no robot can be reached from here).

Most tests use plain fakes with the client methods the backend calls; the last ones put the SDK's
real MissionClient and RobotCommandClient in front of a fake gRPC stub, so that the requests those
clients build from our calls (robot-time pause_time, leases, the stop command) are checked too.
"""

import threading
import time

import pytest
from bosdyn.api import header_pb2, lease_pb2, robot_command_pb2
from bosdyn.api.mission import mission_pb2
from bosdyn.client.exceptions import RpcError
from bosdyn.client.lease import Lease, LeaseWallet
from bosdyn.client.robot_command import RobotCommandBuilder, RobotCommandClient
from bosdyn.client.time_sync import TimedOutError
from bosdyn.mission.client import MissionClient, NoMissionError, NoMissionPlayingError
from bosdyn.util import RobotTimeConverter

from nighthawk_spot.messages import Action
from nighthawk_spot.sdk import CLIENT_NAME, PAUSE_HORIZON_BEATS, BodyLease, SdkBackend
from spot_fakes import (
    BEAT_S,
    FakeCommand,
    FakeLease,
    FakeMission,
    FakeRobotState,
    FakeTimeSync,
    Robot,
    State,
    body_lease,
)

@pytest.fixture
def robot():
    robots = []

    def make(**kwargs) -> Robot:
        robots.append(Robot(**kwargs))
        return robots[-1]

    yield make
    for r in robots:
        r.backend.close()


def heartbeats_running() -> int:
    return sum(thread.name == "mission-heartbeat" for thread in threading.enumerate())


def wait_until(condition, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_pause_while_a_mission_runs_pauses_the_mission(robot):
    r = robot()
    ack = r.send(Action.PAUSE)
    assert (ack.ok, ack.backend) == (True, "sdk")
    assert "paused the running mission (id 17)" in ack.detail
    assert r.mission.pauses == 1
    assert r.command.commands == []


@pytest.mark.parametrize("status", [State.STATUS_NONE, State.STATUS_SUCCESS, State.STATUS_FAILURE])
def test_pause_without_a_running_mission_sends_the_stop_command(robot, status):
    r = robot(status=status)
    ack = r.send(Action.PAUSE)
    assert ack.ok
    assert State.Status.Name(status) in ack.detail and "stop command" in ack.detail
    assert r.mission.pauses == 0
    [(command, lease)] = r.command.commands
    assert command == RobotCommandBuilder.stop_command()
    assert lease == body_lease(1, 1).lease_proto


def test_resume_after_a_stop_command_has_no_mission_to_resume(robot):
    r = robot(status=State.STATUS_NONE)
    r.send(Action.PAUSE)
    ack = r.send(Action.RESUME)
    assert ack.ok and "no mission to resume" in ack.detail
    assert r.mission.plays == []


def test_resume_without_a_pause_from_this_sidecar_plays_nothing(robot):
    r = robot(status=State.STATUS_PAUSED)
    ack = r.send(Action.RESUME)
    assert ack.ok and "has not paused one" in ack.detail
    assert r.mission.plays == []


def test_resume_plays_with_a_rolling_pause_time(robot):
    r = robot()
    r.send(Action.PAUSE)
    ack = r.send(Action.RESUME)
    assert ack.ok and "resumed the mission" in ack.detail
    assert r.time_sync.waits == 1

    wait_until(lambda: r.mission.play_count() >= 4)
    with r.mission.lock:
        plays = list(r.mission.plays)
    for called_at, pause_time, leases in plays:
        # pause_time is the clock read just before the call, plus the horizon.
        assert called_at < pause_time <= called_at + PAUSE_HORIZON_BEATS * BEAT_S
        assert len(leases) == 1 and leases[0].lease_proto.resource == "body"
    pause_times = [pause_time for _, pause_time, _ in plays]
    assert pause_times == sorted(pause_times) and len(set(pause_times)) == len(pause_times)
    # Each PlayMission carries a newer sub-lease than the one before.
    assert [leases[0].lease_proto.sequence[-1] for _, _, leases in plays] == sorted(
        {leases[0].lease_proto.sequence[-1] for _, _, leases in plays}
    )

    assert r.send(Action.RESUME).detail == "mission already playing under this sidecar's heartbeat"


def test_pause_stops_the_heartbeat_before_pausing(robot):
    r = robot()
    r.send(Action.PAUSE)
    r.send(Action.RESUME)
    wait_until(lambda: r.mission.play_count() >= 2)
    assert r.send(Action.PAUSE).ok
    assert heartbeats_running() == 0
    plays_at_pause = r.mission.play_count()
    time.sleep(4 * BEAT_S)
    assert r.mission.play_count() == plays_at_pause
    assert r.mission.pauses == 2 and r.mission.status == State.STATUS_PAUSED


def test_heartbeat_leaves_a_mission_someone_else_paused(robot):
    r = robot()
    r.send(Action.PAUSE)
    r.send(Action.RESUME)
    wait_until(lambda: r.mission.play_count() >= 2)
    r.mission.operator_paused = True
    wait_until(lambda: heartbeats_running() == 0)
    assert r.send(Action.RESUME).detail == "no mission to resume: this sidecar has not paused one"


def test_heartbeat_outlives_a_failed_play(robot):
    r = robot()
    r.send(Action.PAUSE)
    r.send(Action.RESUME)
    r.mission.errors["play_mission"] = [RpcError("link lost")]
    wait_until(lambda: r.mission.play_count() >= 3)


def test_repeated_pause_keeps_the_mission_resumable(robot):
    r = robot()
    r.send(Action.PAUSE)
    ack = r.send(Action.PAUSE)
    assert ack.ok and "already paused by this sidecar" in ack.detail
    assert r.command.commands == []
    assert r.send(Action.RESUME).ok
    assert r.mission.play_count() == 1


def test_sdk_exceptions_become_failed_acks(robot):
    r = robot()
    r.mission.errors["pause_mission"] = [NoMissionPlayingError(mission_pb2.PauseMissionResponse())]
    ack = r.send(Action.PAUSE)
    assert (ack.seq, ack.action, ack.ok) == (1, Action.PAUSE, False)
    assert "NoMissionPlayingError" in ack.detail

    r = robot(status=State.STATUS_NONE)
    r.command.error = RpcError("robot unreachable")
    ack = r.send(Action.PAUSE)
    assert not ack.ok and ack.detail == "RpcError: robot unreachable"

    r = robot(status=State.STATUS_NONE)
    r.mission.errors["get_state"] = [RpcError("timeout")]
    assert not r.send(Action.PAUSE).ok


def test_failed_resume_can_be_retried(robot):
    r = robot()
    r.send(Action.PAUSE)
    r.mission.errors["play_mission"] = [NoMissionError(mission_pb2.PlayMissionResponse())]
    ack = r.send(Action.RESUME)
    assert not ack.ok and "NoMissionError" in ack.detail
    assert r.send(Action.RESUME).ok
    assert r.mission.play_count() == 1


def test_resume_without_time_sync_fails_before_playing(robot):
    r = robot(time_sync=FakeTimeSync(error=TimedOutError()))
    r.send(Action.PAUSE)
    ack = r.send(Action.RESUME)
    assert not ack.ok and ack.detail.startswith("TimedOutError")
    assert r.mission.plays == []


def test_close_stops_the_heartbeat_and_returns_the_lease(robot):
    r = robot()
    r.send(Action.PAUSE)
    r.send(Action.RESUME)
    r.backend.close()
    assert heartbeats_running() == 0
    assert r.lease.closed


def test_heartbeat_must_be_positive():
    with pytest.raises(ValueError):
        SdkBackend(FakeMission(), FakeCommand(), FakeTimeSync(), FakeLease(), FakeRobotState(), heartbeat_s=0)


class FakeLeaseClient:
    """LeaseClient's take/acquire/list_leases, filling a real LeaseWallet the way the SDK's client does."""

    def __init__(self):
        self.lease_wallet = LeaseWallet()
        self.calls: list[str] = []
        self.owner = lease_pb2.LeaseOwner()

    def _grant(self, how: str):
        self.calls.append(how)
        self.lease_wallet.add(body_lease(len(self.calls)))

    def take(self, timeout=None):
        self._grant("take")

    def acquire(self, timeout=None):
        self._grant("acquire")

    def list_leases(self, timeout=None):
        return [lease_pb2.LeaseResource(resource="body", lease_owner=self.owner)]


class FakeKeepAlive:
    made: list["FakeKeepAlive"] = []

    def __init__(self, lease_client, return_at_exit=False):
        self.return_at_exit = return_at_exit
        self.shut_down = False
        FakeKeepAlive.made.append(self)

    def shutdown(self):
        self.shut_down = True


def test_body_lease_is_acquired_once_never_taken_kept_alive_and_returned():
    FakeKeepAlive.made = []
    client = FakeLeaseClient()
    lease = BodyLease(client, keepalive_factory=FakeKeepAlive)
    assert client.calls == [] and FakeKeepAlive.made == []  # nothing is acquired before it is needed

    first, second = lease.advance(), lease.advance()
    assert client.calls == ["acquire"]
    assert second.compare(first) == Lease.CompareResult.NEWER
    [keepalive] = FakeKeepAlive.made
    assert keepalive.return_at_exit

    # Taken from us (the wallet forgets it): the next command obtains it again.
    client.lease_wallet.remove(second)
    lease.advance()
    assert len(client.calls) == 2 and len(FakeKeepAlive.made) == 1

    lease.close()
    assert keepalive.shut_down
    assert "take" not in client.calls


def test_body_lease_names_another_owner_and_not_itself():
    client = FakeLeaseClient()
    lease = BodyLease(client)
    assert lease.owner() is None
    client.owner.CopyFrom(lease_pb2.LeaseOwner(client_name=f"{CLIENT_NAME}:host:42"))
    assert lease.owner() is None
    client.owner.CopyFrom(lease_pb2.LeaseOwner(client_name="tablet:ipad", user_name="operator"))
    assert lease.owner() == "tablet:ipad (user operator)"


def ok_header():
    return header_pb2.ResponseHeader(error=header_pb2.CommonError(code=header_pb2.CommonError.CODE_OK))


class FakeRpc:
    """One gRPC method of a stub: records requests, answers a canned response."""

    def __init__(self, method: str, response):
        self._method = method.encode()  # the SDK's client names its loggers after it
        self.response = response
        self.requests = []

    def __call__(self, request, timeout=None, **kwargs):
        self.requests.append(request)
        return self.response


class FakeMissionStub:
    def __init__(self, status):
        self.GetState = FakeRpc(
            "/bosdyn.api.mission.MissionService/GetState",
            mission_pb2.GetStateResponse(header=ok_header(), state=State(status=status)),
        )
        self.PauseMission = FakeRpc(
            "/bosdyn.api.mission.MissionService/PauseMission",
            mission_pb2.PauseMissionResponse(
                header=ok_header(), status=mission_pb2.PauseMissionResponse.STATUS_OK
            ),
        )
        self.PlayMission = FakeRpc(
            "/bosdyn.api.mission.MissionService/PlayMission",
            mission_pb2.PlayMissionResponse(
                header=ok_header(), status=mission_pb2.PlayMissionResponse.STATUS_OK
            ),
        )


class FakeTimeSyncEndpoint:
    """What robot.time_sync.endpoint gives the clients: the clock skew to robot time."""

    clock_identifier = "test-clock"

    def __init__(self, skew_s: float):
        self._converter = RobotTimeConverter(int(skew_s * 1e9))

    def robot_timestamp_from_local_secs(self, local_time_secs):
        return self._converter.robot_timestamp_from_local_secs(local_time_secs)


def sdk_clients(mission_status, skew_s=0.0):
    mission = MissionClient()
    mission._stub = FakeMissionStub(mission_status)
    mission._timesync_endpoint = FakeTimeSyncEndpoint(skew_s)
    command = RobotCommandClient()
    command._stub = type("Stub", (), {})()
    command._stub.RobotCommand = FakeRpc(
        "/bosdyn.api.RobotCommandService/RobotCommand",
        robot_command_pb2.RobotCommandResponse(
            header=ok_header(), status=robot_command_pb2.RobotCommandResponse.STATUS_OK, robot_command_id=3
        ),
    )
    command._timesync_endpoint = FakeTimeSyncEndpoint(skew_s)
    return mission, command


def test_real_mission_client_gets_pause_time_in_robot_time():
    mission, command = sdk_clients(State.STATUS_RUNNING, skew_s=50.0)
    backend = SdkBackend(
        mission, command, FakeTimeSync(), FakeLease(), FakeRobotState(), heartbeat_s=1.0, clock=lambda: 1000.0
    )
    try:
        assert backend.pause().ok
        assert len(mission._stub.PauseMission.requests) == 1
        assert backend.resume().ok
    finally:
        backend.close()
    [play] = mission._stub.PlayMission.requests
    # Local 1000 s + a 3 s horizon, shifted by the robot's clock being 50 s ahead.
    assert (play.pause_time.seconds, play.pause_time.nanos) == (1053, 0)
    assert [lease.resource for lease in play.leases] == ["body"]


def test_real_command_client_sends_the_stop_command_with_our_lease():
    mission, command = sdk_clients(State.STATUS_NONE)
    backend = SdkBackend(mission, command, FakeTimeSync(), FakeLease(), FakeRobotState())
    assert backend.pause().ok
    [sent] = command._stub.RobotCommand.requests
    assert sent.command == RobotCommandBuilder.stop_command()
    assert sent.lease == body_lease(1, 1).lease_proto
    assert mission._stub.PauseMission.requests == []
