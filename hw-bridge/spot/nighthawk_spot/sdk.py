"""The sdk backend: pauses and resumes a real Spot through the Boston Dynamics Python SDK.

Importing this module imports bosdyn; the CLI imports it only for `--backend sdk`, so the sim backend
runs without the SDK. See ../README.md ("The sdk backend") for the lease and time-sync model.
"""

from __future__ import annotations

import enum
import logging
import os
import threading
import time
from typing import Any, Callable

import bosdyn.client
import bosdyn.client.lease
from bosdyn.api import robot_state_pb2
from bosdyn.api.mission import mission_pb2
from bosdyn.client.lease import Lease, LeaseClient, LeaseKeepAlive
from bosdyn.client.robot_command import RobotCommandBuilder, RobotCommandClient
from bosdyn.client.robot_state import RobotStateClient
from bosdyn.mission.client import MissionClient

from .backends import Outcome

log = logging.getLogger(__name__)

State = mission_pb2.State

# pause_time runs this many heartbeats ahead: one late or lost PlayMission must not pause the
# mission, but a dead sidecar must pause it within a few seconds.
PAUSE_HORIZON_BEATS = 3.0
TIME_SYNC_TIMEOUT_S = 5.0
CLIENT_NAME = "NightHawkSpotSidecar"


def status_name(status: int) -> str:
    return State.Status.Name(status)


class BodyLease:
    """The body lease, acquired on first use (not at start-up) and kept alive until close().

    It is never *taken*: Boston Dynamics' lease guidance reserves TakeLease for a human, and a
    lease someone else holds means the robot is theirs (`owner()` says who, and the hold keeper
    answers `unavailable`). Acquiring lazily matters too: pausing a running mission needs no lease;
    only the stop command and PlayMission do.
    """

    def __init__(self, lease_client: Any, keepalive_factory: Callable[..., Any] = LeaseKeepAlive,
                 rpc_timeout_s: float = 5.0):
        self._client = lease_client
        self._keepalive_factory = keepalive_factory
        self._keepalive: Any = None
        self._timeout_s = rpc_timeout_s

    def owner(self) -> str | None:
        """Who other than this sidecar holds the body lease, or None (free, stale, or ours)."""
        for resource in self._client.list_leases(timeout=self._timeout_s):
            if resource.resource != "body" or resource.is_stale:
                continue
            name = resource.lease_owner.client_name
            if name and not name.startswith(CLIENT_NAME):
                user = resource.lease_owner.user_name
                return f"{name}" + (f" (user {user})" if user else "")
        return None

    def advance(self) -> Lease:
        """A fresh sub-sequence of our body lease for one command, acquiring the lease if we lack it
        (this fails while anyone else holds it: it is never taken)."""
        wallet = self._client.lease_wallet
        try:
            wallet.get_lease()
        except bosdyn.client.lease.Error:
            # Not held yet, or taken from us since (the wallet learns that from lease-use results).
            self._client.acquire(timeout=self._timeout_s)
        if self._keepalive is None:
            self._keepalive = self._keepalive_factory(self._client, return_at_exit=True)
        return wallet.advance()

    def close(self) -> None:
        if self._keepalive is not None:
            self._keepalive.shutdown()
            self._keepalive = None


class _PausedBy(enum.Enum):
    NOTHING = enum.auto()
    MISSION = enum.auto()  # pause_mission on a running mission: resume plays it again
    STOP = enum.auto()  # stop command, no mission was running: nothing to resume


class _Heartbeat:
    """Calls beat() every interval_s on its own thread until beat() returns False or stop()."""

    def __init__(self, beat: Callable[[], bool], interval_s: float):
        self._beat = beat
        self._interval_s = interval_s
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mission-heartbeat", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stopped.wait(self._interval_s):
            try:
                if not self._beat():
                    return
            except Exception:
                # The next beat may get through; if none does, the mission pauses itself at the last
                # pause_time, which is the behaviour we want on a lost link.
                log.warning("mission heartbeat failed", exc_info=True)

    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self) -> None:
        self._stopped.set()
        self._thread.join()


class SdkBackend:
    """Pause = pause_mission if a mission is running, else a stop command; resume = PlayMission with a
    rolling pause_time.

    The clients are the SDK's (MissionClient, RobotCommandClient, robot.time_sync, BodyLease), or
    stand-ins with the same methods in the tests.
    """

    name = "sdk"

    def __init__(
        self,
        mission_client: Any,
        command_client: Any,
        time_sync: Any,
        lease: Any,
        robot_state: Any,
        heartbeat_s: float = 1.0,
        clock: Callable[[], float] = time.time,
    ):
        if heartbeat_s <= 0:
            raise ValueError(f"heartbeat_s must be > 0, got {heartbeat_s}")
        self._mission = mission_client
        self._command = command_client
        self._time_sync = time_sync
        self._lease = lease
        self._robot_state = robot_state
        self._heartbeat_s = heartbeat_s
        self._horizon_s = PAUSE_HORIZON_BEATS * heartbeat_s
        self._clock = clock
        self._paused_by = _PausedBy.NOTHING
        self._heartbeat: _Heartbeat | None = None

    def pause(self) -> Outcome:
        return self._pause()

    def resume(self) -> Outcome:
        return self._resume()

    def operator(self) -> str | None:
        owner = self._lease.owner()
        if owner:
            return f"the body lease is held by {owner}"
        status = self._mission.get_state().status
        if status == State.STATUS_PAUSED and self._paused_by is not _PausedBy.MISSION:
            return "the mission was paused by someone other than this sidecar (the operator)"
        if status == State.STATUS_RUNNING and self._paused_by is _PausedBy.MISSION:
            return "the mission was played again by someone other than this sidecar (the operator)"
        return None

    def release_blocker(self) -> str | None:
        state = self._robot_state.get_robot_state()
        engaged = [e.name for e in state.estop_states if e.state == robot_state_pb2.EStopState.STATE_ESTOPPED]
        if engaged:
            return f"E-Stop engaged ({', '.join(engaged)})"
        power = state.power_state.motor_power_state
        if power != robot_state_pb2.PowerState.MOTOR_POWER_STATE_ON:
            return f"motor power is {robot_state_pb2.PowerState.MotorPowerState.Name(power)}"
        critical = [
            f.name for f in state.system_fault_state.faults if f.severity == robot_state_pb2.SystemFault.SEVERITY_CRITICAL
        ]
        if critical:
            return f"critical fault ({', '.join(critical)})"
        return None

    def close(self) -> None:
        # Without the heartbeat the mission pauses itself within one horizon; the lease goes back.
        self._stop_heartbeat()
        self._lease.close()

    def _pause(self) -> Outcome:
        # First, or the heartbeat would play the mission again right after pause_mission. Should an
        # RPC below fail, a stopped heartbeat still pauses the mission within one horizon.
        self._stop_heartbeat()
        state = self._mission.get_state()
        if state.status == State.STATUS_RUNNING:
            self._mission.pause_mission()
            self._paused_by = _PausedBy.MISSION
            return Outcome(True, f"paused the running mission{_mission_label(state)} with PauseMission")
        if state.status == State.STATUS_PAUSED and self._paused_by is _PausedBy.MISSION:
            return Outcome(True, f"mission{_mission_label(state)} already paused by this sidecar")
        self._command.robot_command(
            RobotCommandBuilder.stop_command(), lease=self._lease.advance().lease_proto
        )
        self._paused_by = _PausedBy.STOP
        return Outcome(True, f"no mission running (mission {status_name(state.status)}): sent a stop command")

    def _resume(self) -> Outcome:
        if self._paused_by is _PausedBy.STOP:
            self._paused_by = _PausedBy.NOTHING
            return Outcome(
                True, "no mission to resume: the pause was a stop command (no mission was running)"
            )
        if self._paused_by is _PausedBy.NOTHING:
            if self._heartbeat is not None and self._heartbeat.alive():
                return Outcome(True, "mission already playing under this sidecar's heartbeat")
            # Never resume a pause this sidecar did not make: it may be the operator's.
            return Outcome(True, "no mission to resume: this sidecar has not paused one")
        # pause_time is converted to robot time with the time-sync estimate; without one, fail here
        # rather than send a pause_time in the wrong clock.
        self._time_sync.wait_for_sync(timeout_sec=TIME_SYNC_TIMEOUT_S)
        self._play()
        self._paused_by = _PausedBy.NOTHING
        self._heartbeat = _Heartbeat(self._beat, self._heartbeat_s)
        return Outcome(
            True,
            f"resumed the mission (PlayMission, pause_time {self._horizon_s:g} s ahead, "
            f"renewed every {self._heartbeat_s:g} s)",
        )

    def _play(self) -> None:
        # Local time: MissionClient converts it to robot time with its time-sync endpoint.
        self._mission.play_mission(self._clock() + self._horizon_s, leases=[self._lease.advance()])

    def _beat(self) -> bool:
        status = self._mission.get_state().status
        if status != State.STATUS_RUNNING:
            # Finished, failed, or paused by someone else (the operator's pause wins): playing it
            # again from here would override them.
            log.info("mission is %s: heartbeat stops", status_name(status))
            return False
        self._play()
        return True

    def _stop_heartbeat(self) -> None:
        if self._heartbeat is not None:
            self._heartbeat.stop()
            self._heartbeat = None


def _mission_label(state: Any) -> str:
    return f" (id {state.mission_id})" if state.mission_id else ""


class SdkSetupError(RuntimeError):
    """The robot cannot be used: missing credentials, unreachable, login refused, no time sync."""


def connect(hostname: str, heartbeat_s: float, rpc_timeout_s: float) -> SdkBackend:
    """Logs in to the robot at `hostname` (credentials from BOSDYN_CLIENT_USERNAME/PASSWORD) and
    builds the backend on the SDK's own clients."""
    username = os.environ.get("BOSDYN_CLIENT_USERNAME")
    password = os.environ.get("BOSDYN_CLIENT_PASSWORD")
    if not username or not password:
        raise SdkSetupError("set BOSDYN_CLIENT_USERNAME and BOSDYN_CLIENT_PASSWORD to the robot's login")
    try:
        # MissionClient is not among the standard SDK's default clients.
        robot = bosdyn.client.create_standard_sdk(CLIENT_NAME, [MissionClient]).create_robot(hostname)
        robot.authenticate(username, password)
        robot.time_sync.wait_for_sync(timeout_sec=TIME_SYNC_TIMEOUT_S)
        # After time sync has started: MissionClient picks robot.time_sync's endpoint up when created.
        mission_client = robot.ensure_client(MissionClient.default_service_name)
        command_client = robot.ensure_client(RobotCommandClient.default_service_name)
        lease_client = robot.ensure_client(LeaseClient.default_service_name)
        state_client = robot.ensure_client(RobotStateClient.default_service_name)
    except Exception as err:
        raise SdkSetupError(
            f"cannot connect to the robot at {hostname}: {type(err).__name__}: {err}"
        ) from err
    return SdkBackend(
        mission_client,
        command_client,
        robot.time_sync,
        BodyLease(lease_client, rpc_timeout_s=rpc_timeout_s),
        state_client,
        heartbeat_s=heartbeat_s,
    )
