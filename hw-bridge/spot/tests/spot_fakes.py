"""Stand-ins for the Boston Dynamics SDK's clients, with a robot and mission that obey them: the sdk
backend's tests and the fault-injection suite (tests/faults) put the backend in front of these."""

import threading
import time

from bosdyn.api import lease_pb2, robot_state_pb2
from bosdyn.api.mission import mission_pb2
from bosdyn.client.lease import Lease

from nighthawk_spot.holds import _describe
from nighthawk_spot.messages import Ack, Action
from nighthawk_spot.sdk import SdkBackend

State = mission_pb2.State
BEAT_S = 0.05


def body_lease(*sequence: int) -> Lease:
    return Lease(lease_pb2.Lease(resource="body", epoch="test-epoch", sequence=list(sequence)))


class FakeMission:
    """MissionClient's get_state / pause_mission / play_mission, with a mission that obeys them."""

    def __init__(self, status=State.STATUS_RUNNING):
        self.status = status
        self.operator_paused = False  # as if paused from the tablet: PlayMission no longer moves it
        self.lock = threading.Lock()
        self.pauses = 0
        self.plays: list[tuple[float, float, list]] = []  # (local time of the call, pause_time, leases)
        self.errors: dict[str, list[Exception]] = {}

    def _raise_queued(self, method):
        queued = self.errors.get(method)
        if queued:
            raise queued.pop(0)

    def get_state(self):
        self._raise_queued("get_state")
        return State(status=State.STATUS_PAUSED if self.operator_paused else self.status, mission_id=17)

    def pause_mission(self):
        self._raise_queued("pause_mission")
        self.pauses += 1
        self.status = State.STATUS_PAUSED

    def play_mission(self, pause_time_secs, leases=()):
        self._raise_queued("play_mission")
        with self.lock:
            self.plays.append((time.time(), pause_time_secs, list(leases)))
        self.status = State.STATUS_RUNNING

    def play_count(self) -> int:
        with self.lock:
            return len(self.plays)


class FakeCommand:
    def __init__(self):
        self.commands = []
        self.error: Exception | None = None

    def robot_command(self, command, lease=None):
        if self.error:
            raise self.error
        self.commands.append((command, lease))
        return 1


class FakeTimeSync:
    def __init__(self, error: Exception | None = None):
        self.error = error
        self.waits = 0

    def wait_for_sync(self, timeout_sec=3.0):
        if self.error:
            raise self.error
        self.waits += 1


class FakeLease:
    def __init__(self):
        self.issued = 0
        self.closed = False
        self.held_by: str | None = None  # another client, as BodyLease.owner() reports it

    def owner(self):
        return self.held_by

    def advance(self) -> Lease:
        self.issued += 1
        return body_lease(1, self.issued)

    def close(self):
        self.closed = True


class FakeRobotState:
    """RobotStateClient.get_robot_state with a real RobotState: E-Stop, motor power, faults."""

    def __init__(self):
        self.estopped: list[str] = []
        self.power = robot_state_pb2.PowerState.MOTOR_POWER_STATE_ON
        self.critical_faults: list[str] = []

    def get_robot_state(self, timeout=None):
        estop = robot_state_pb2.EStopState
        return robot_state_pb2.RobotState(
            estop_states=[estop(name=n, state=estop.STATE_ESTOPPED) for n in self.estopped]
            + [estop(name="software", state=estop.STATE_NOT_ESTOPPED)],
            power_state=robot_state_pb2.PowerState(motor_power_state=self.power),
            system_fault_state=robot_state_pb2.SystemFaultState(
                faults=[
                    robot_state_pb2.SystemFault(name=n, severity=robot_state_pb2.SystemFault.SEVERITY_CRITICAL)
                    for n in self.critical_faults
                ]
            ),
        )


class Robot:
    def __init__(self, status=State.STATUS_RUNNING, time_sync=None):
        self.mission = FakeMission(status)
        self.command = FakeCommand()
        self.time_sync = time_sync or FakeTimeSync()
        self.lease = FakeLease()
        self.state = FakeRobotState()
        self.backend = SdkBackend(
            self.mission, self.command, self.time_sync, self.lease, self.state, heartbeat_s=BEAT_S
        )
        self.seq = 0

    def send(self, action: Action) -> Ack:
        """The backend's answer to one action, as an ack (what it raises becomes ok=false)."""
        self.seq += 1
        try:
            outcome = self.backend.pause() if action is Action.PAUSE else self.backend.resume()
        except Exception as err:
            return Ack(self.seq, action, False, _describe(err), self.backend.name)
        return Ack(self.seq, action, outcome.ok, outcome.detail, self.backend.name)


