"""What a backend is, and the sim backend that drives the graph's simulated robot."""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass
from typing import Callable, Protocol

from .messages import Action, SimCommand

log = logging.getLogger(__name__)

# (key, JSON payload): how a backend publishes without depending on a zenoh session directly.
Publish = Callable[[str, bytes], None]


@dataclass(frozen=True)
class Outcome:
    ok: bool
    detail: str


class Backend(Protocol):
    """Stops and restarts the robot's walk for the hold keeper; any method may raise, and the
    keeper bounds every call with its RPC timeout."""

    name: str

    def pause(self) -> Outcome: ...

    def resume(self) -> Outcome: ...

    def operator(self) -> str | None:
        """Why the robot is its operator's now (a human holds the lease, or paused the mission),
        or None."""

    def release_blocker(self) -> str | None:
        """Why the robot must not walk on now (E-Stop, motor power, a fault), or None."""

    def close(self) -> None: ...


class SimBackend:
    """The graph's simulated robot, on `spot/<robot>/sim`, with a simulated operator and robot
    condition set from `spot/<robot>/sim/operator` (a JSON object: `lease` "human" or null,
    `paused` true when the operator paused the mission, `estop` true when E-Stop is engaged)."""

    name = "sim"

    def __init__(self, publish: Publish, sim_key: str):
        self._publish = publish
        self._sim_key = sim_key
        self._seq = 0
        self._lock = threading.Lock()
        self._human_lease = False
        self._operator_paused = False
        self._estop = False
        self._last: bytes | None = None

    def _send(self, action: Action) -> Outcome:
        with self._lock:
            self._seq += 1
            self._last = SimCommand(self._seq, action).to_json()
            payload = self._last
        self._publish(self._sim_key, payload)
        return Outcome(True, f"sent {action.value} to the simulated robot on {self._sim_key}")

    def restate(self) -> None:
        """Sends the last command again: the simulated robot sits across the Zenoh link, and one
        sent while the link was down must still reach it (the graph ignores a seq it has seen)."""
        with self._lock:
            payload = self._last
        if payload is not None:
            self._publish(self._sim_key, payload)

    def pause(self) -> Outcome:
        return self._send(Action.PAUSE)

    def resume(self) -> Outcome:
        return self._send(Action.RESUME)

    def set_operator(self, payload: bytes) -> None:
        """The simulated operator's and robot's condition (tests and demos play the human)."""
        try:
            condition = json.loads(payload)
            if not isinstance(condition, dict):
                raise ValueError("not a JSON object")
        except ValueError as err:
            log.warning("malformed simulated operator condition ignored: %s", err)
            return
        with self._lock:
            self._human_lease = condition.get("lease") == "human"
            self._operator_paused = condition.get("paused") is True
            self._estop = condition.get("estop") is True
        log.info("simulated operator: %s", condition)

    def operator(self) -> str | None:
        with self._lock:
            if self._human_lease:
                return "a human holds the simulated robot's body lease"
            if self._operator_paused:
                return "the operator paused the simulated mission"
        return None

    def release_blocker(self) -> str | None:
        with self._lock:
            return "the simulated robot's E-Stop is engaged" if self._estop else None

    def close(self) -> None:
        """The simulated robot keeps no state here."""
