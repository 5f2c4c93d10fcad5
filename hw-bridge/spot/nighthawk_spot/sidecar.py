"""The sidecar proper: requests in from `spot/<robot>/cmd`, through a backend, acks out on `.../ack`."""

from __future__ import annotations

import json
import logging
import queue
import re
import threading
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

from .backends import Backend
from .messages import Ack, MalformedRequest, parse_request

log = logging.getLogger(__name__)

# A robot id is one key-expression chunk: no '/', and none of zenoh's wildcard or special characters.
_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
# How long the request loop blocks before it looks at its stop event again.
_POLL_S = 0.1


@dataclass(frozen=True)
class Keys:
    cmd: str
    ack: str
    sim: str

    @classmethod
    def for_robot(cls, robot: str) -> Keys:
        if not _ROBOT_ID.fullmatch(robot):
            raise ValueError(f"robot id {robot!r} must be 1-64 characters of [A-Za-z0-9_-]")
        return cls(cmd=f"spot/{robot}/cmd", ack=f"spot/{robot}/ack", sim=f"spot/{robot}/sim")


def zenoh_config(connect: list[str], listen: list[str], scouting: bool, config_file: str | None = None) -> zenoh.Config:
    """A peer session, or the session a Zenoh json5 file describes (the sidecar's mutual-TLS
    config from `nighthawk security init`), with the endpoints given here on top."""
    if config_file is not None:
        conf = zenoh.Config.from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if not scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def json_publisher(session: Any) -> Callable[[str, bytes], None]:
    def publish(key: str, payload: bytes) -> None:
        session.put(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)

    return publish


def _describe(err: Exception) -> str:
    text = str(err)
    # The SDK's errors already name their class in their text ("RpcError: ...").
    return text if type(err).__name__ in text else f"{type(err).__name__}: {text}"


class Sidecar:
    def __init__(self, session: Any, keys: Keys, backend: Backend):
        self._session = session
        self._keys = keys
        self._backend = backend
        self._publish = json_publisher(session)

    def process(self, payload: bytes) -> Ack | None:
        """The ack for one payload from the cmd key; None when not even a seq could be read."""
        try:
            request = parse_request(payload)
        except MalformedRequest as err:
            log.warning("malformed request %r: %s", payload[:200], err)
            if err.seq is None:
                return None
            return Ack(err.seq, err.action, False, f"malformed request: {err}", self._backend.name)
        log.info("request seq=%d %s (reason: %s)", request.seq, request.action.value, request.reason or "-")
        try:
            outcome = self._backend.handle(request)
        except Exception as err:
            # Whatever the robot or SDK raises is the answer to this request, not a reason to stop
            # serving the next one.
            log.exception("seq=%d %s failed", request.seq, request.action.value)
            return Ack(request.seq, request.action, False, _describe(err), self._backend.name)
        return Ack(request.seq, request.action, outcome.ok, outcome.detail, self._backend.name)

    def serve(self, stop: threading.Event, on_ready: Callable[[], None]) -> None:
        """Serves requests one at a time, in arrival order, until `stop` is set."""
        # The zenoh callback only queues: a backend may block for seconds on the robot, and that must
        # not happen on zenoh's own thread.
        inbox: queue.Queue[bytes] = queue.Queue()
        subscriber = self._session.declare_subscriber(
            self._keys.cmd, lambda sample: inbox.put(sample.payload.to_bytes())
        )
        try:
            on_ready()
            while not stop.is_set():
                try:
                    payload = inbox.get(timeout=_POLL_S)
                except queue.Empty:
                    continue
                ack = self.process(payload)
                if ack is None:
                    continue
                log.info("ack seq=%d ok=%s: %s", ack.seq, ack.ok, ack.detail)
                try:
                    self._publish(self._keys.ack, ack.to_json())
                except zenoh.ZError:
                    log.exception("could not put the ack for seq=%d on %s", ack.seq, self._keys.ack)
        finally:
            subscriber.undeclare()
