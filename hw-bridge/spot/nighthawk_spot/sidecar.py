"""The sidecar proper: requests in from `spot/<robot>/cmd`, through the hold keeper and a backend, acks
out on `.../ack`, the robot state on `nighthawk/<robot>/spot/state`."""

from __future__ import annotations

import collections
import json
import logging
import re
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import zenoh

from .backends import Backend, SimBackend
from .holds import HoldKeeper
from .messages import Ack, MalformedRequest, parse_request

log = logging.getLogger(__name__)

# A robot id is one key-expression chunk: no '/', and none of zenoh's wildcard or special characters.
_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
# How long the request loop blocks before it looks at its stop event again.
_POLL_S = 0.1
# Expiry resolution, and how often the robot state goes out when nothing changes.
_TICK_S = 0.05
_STATE_EVERY_S = 0.5
INBOX_CAPACITY = 64
_RECONNECT = {"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}


@dataclass(frozen=True)
class Keys:
    cmd: str
    ack: str
    sim: str
    sim_operator: str
    state: str

    @classmethod
    def for_robot(cls, robot: str) -> Keys:
        if not _ROBOT_ID.fullmatch(robot):
            raise ValueError(f"robot id {robot!r} must be 1-64 characters of [A-Za-z0-9_-]")
        return cls(
            cmd=f"spot/{robot}/cmd",
            ack=f"spot/{robot}/ack",
            sim=f"spot/{robot}/sim",
            sim_operator=f"spot/{robot}/sim/operator",
            state=f"nighthawk/{robot}/spot/state",
        )


def zenoh_config(connect: list[str], listen: list[str], config_file: str | None = None) -> zenoh.Config:
    """A peer session that listens only where told and never scouts, or the session a Zenoh json5
    file describes (the sidecar's mutual-TLS config from `nighthawk security init`), with the
    endpoints given here on top."""
    if config_file is not None:
        conf = zenoh.Config.from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        # A peer listens on every interface by default: only where asked.
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    # Scouting would open a session with any peer on the LAN that answers.
    conf.insert_json5("scouting/multicast/enabled", "false")
    # A link to the graph that drops during a hold must come back within seconds, not after
    # zenoh's backoff has grown: the state that reconciles both sides travels on it.
    conf.insert_json5("connect/retry", json.dumps(_RECONNECT))
    return conf


def _endpoints(conf: zenoh.Config, key: str) -> list[str]:
    value = json.loads(conf.get_json(key))
    if isinstance(value, dict):
        mode = json.loads(conf.get_json("mode")) or "peer"
        value = value.get(mode, [])
    return [e for e in value or [] if isinstance(e, str)]


def _is_loopback(endpoint: str) -> bool:
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def exposures(conf: zenoh.Config) -> list[str]:
    """Every endpoint through which an unauthenticated party could send this sidecar commands or
    read its robot state: plain (or TLS without mutual TLS) off loopback, the rule `nighthawk run`
    applies to its own sessions."""
    mtls = json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    found = []
    for key in ("listen/endpoints", "connect/endpoints"):
        for endpoint in _endpoints(conf, key):
            if _is_loopback(endpoint) or endpoint.startswith("tls/") and mtls:
                continue
            why = "TLS without mutual TLS" if endpoint.startswith("tls/") else "plain, unauthenticated"
            found.append(f"{key.split('/')[0]} {endpoint} ({why})")
    return found


def json_publisher(session: Any) -> Callable[[str, bytes], None]:
    def publish(key: str, payload: bytes) -> None:
        session.put(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)

    return publish


class Inbox:
    """A bounded request queue that drops the *oldest* when full: the newest request (a release,
    a renewal) matters more than a backlog a flood left behind."""

    def __init__(self, capacity: int = INBOX_CAPACITY):
        self._items: collections.deque[bytes] = collections.deque(maxlen=capacity)
        self._ready = threading.Condition()
        self.dropped = 0

    def put(self, payload: bytes) -> None:
        with self._ready:
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
                if self.dropped & (self.dropped - 1) == 0:
                    log.warning("request queue full: %d oldest requests dropped so far", self.dropped)
            self._items.append(payload)
            self._ready.notify()

    def get(self, timeout_s: float) -> bytes | None:
        with self._ready:
            if not self._items:
                self._ready.wait(timeout_s)
            return self._items.popleft() if self._items else None


class Sidecar:
    def __init__(self, session: Any, keys: Keys, backend: Backend, max_hold_s: float = 120.0,
                 rpc_timeout_s: float = 5.0):
        self._session = session
        self._keys = keys
        self._backend = backend
        self._publish = json_publisher(session) if session is not None else (lambda key, payload: None)
        # One state message at a time, each read inside the lock: a late periodic one can never
        # overtake the newer one of a change.
        self._state_lock = threading.Lock()
        self.keeper = HoldKeeper(
            backend, lambda _state: self.publish_state(), max_hold_s=max_hold_s, rpc_timeout_s=rpc_timeout_s
        )

    def publish_state(self) -> None:
        with self._state_lock:
            state = self.keeper.state()
            try:
                self._publish(self._keys.state, state.to_json())
            except zenoh.ZError:
                log.warning("could not put the robot state on %s", self._keys.state, exc_info=True)

    def process(self, payload: bytes) -> Ack | None:
        """The ack for one payload from the cmd key; None when not even a seq could be read."""
        try:
            request = parse_request(payload)
        except MalformedRequest as err:
            log.warning("malformed request %r: %s", payload[:200], err)
            if err.seq is None:
                return None
            return Ack(err.seq, err.action, False, f"malformed request: {err}", self._backend.name)
        log.info(
            "request seq=%d %s hold %s (reason: %s)",
            request.seq, request.action.value, request.hold_id, request.reason or "-",
        )
        answer = self.keeper.handle(request)
        return Ack(request.seq, request.action, answer.ok, answer.detail, self._backend.name,
                   hold_id=request.hold_id, outcome=answer.outcome)

    def _tick(self, stop: threading.Event) -> None:
        last_state = 0.0
        while not stop.wait(_TICK_S):
            try:
                self.keeper.tick()
            except Exception:
                log.exception("hold keeper tick failed")
            now = time.monotonic()
            if now - last_state >= _STATE_EVERY_S:
                last_state = now
                self.publish_state()
                if isinstance(self._backend, SimBackend):
                    try:
                        self._backend.restate()
                    except zenoh.ZError:
                        log.debug("could not restate the simulated robot's command", exc_info=True)

    def serve(self, stop: threading.Event, on_ready: Callable[[], None]) -> None:
        """Serves requests one at a time, in arrival order, until `stop` is set; expiry and the
        robot state run on their own thread, so a slow request never delays a release by expiry
        longer than one bounded call."""
        # The zenoh callback only queues: a backend may block on the robot, and that must not
        # happen on zenoh's own thread.
        inbox = Inbox()
        subscribers = [self._session.declare_subscriber(self._keys.cmd, lambda s: inbox.put(s.payload.to_bytes()))]
        if isinstance(self._backend, SimBackend):
            backend = self._backend
            subscribers.append(self._session.declare_subscriber(
                self._keys.sim_operator, lambda s: backend.set_operator(s.payload.to_bytes())
            ))
        ticker = threading.Thread(target=self._tick, args=(stop,), name="hold-ticker", daemon=True)
        ticker.start()
        try:
            self.publish_state()
            on_ready()
            while not stop.is_set():
                payload = inbox.get(timeout_s=_POLL_S)
                if payload is None:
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
            stop.set()
            ticker.join()
            # A hold still open is released now rather than at its deadline.
            self.keeper.close()
            self.publish_state()
            for subscriber in subscribers:
                subscriber.undeclare()
