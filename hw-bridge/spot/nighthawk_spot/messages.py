"""The JSON messages exchanged with the graph's Zenoh bridge (see ../README.md, "Protocol")."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass


class Action(enum.Enum):
    PAUSE = "pause"
    RENEW = "renew"
    RESUME = "resume"


class Outcome(enum.Enum):
    """What the sidecar made of a request (the ack's `outcome`)."""

    HELD = "held"
    RENEWED = "renewed"
    RELEASED = "released"
    UNAVAILABLE = "unavailable"
    STALE = "stale"
    FAILED = "failed"


class Holder(enum.Enum):
    NONE = "none"
    NIGHTHAWK = "nighthawk"
    OPERATOR = "operator"


class Release(enum.Enum):
    """How a hold ended."""

    RESUME = "resume"
    EXPIRED = "expired"
    OPERATOR = "operator"


# A hold id is printable and short: it is logged and goes back out in every state message.
_HOLD_ID_MAX = 128


@dataclass(frozen=True)
class Request:
    """A request from the graph, read from `spot/<robot>/cmd`: about NightHawk's hold `hold_id`.

    `expires_in_s` (pause, renew): the hold ends this long after the request arrives unless renewed.
    """

    seq: int
    action: Action
    reason: str
    hold_id: str
    expires_in_s: float | None = None


@dataclass(frozen=True)
class Ack:
    """The answer to one request, put on `spot/<robot>/ack`.

    `action` is None only for a malformed request whose action could not be read; the ack is still
    sent (with ok=false) so the bridge does not wait out its timeout on that seq.
    """

    seq: int
    action: Action | None
    ok: bool
    detail: str
    backend: str
    hold_id: str | None = None
    outcome: Outcome | None = None

    def to_json(self) -> bytes:
        return json.dumps(
            {
                "seq": self.seq,
                "action": self.action.value if self.action else None,
                "ok": self.ok,
                "detail": self.detail,
                "backend": self.backend,
                "hold_id": self.hold_id,
                "outcome": self.outcome.value if self.outcome else None,
            }
        ).encode()


@dataclass(frozen=True)
class State:
    """`nighthawk/<robot>/spot/state`: who holds the robot, until when, how the last hold ended."""

    hold: Holder
    hold_id: str | None
    expires_in_s: float | None
    released: Release | None
    released_id: str | None
    alarm: str | None
    backend: str

    def to_json(self) -> bytes:
        return json.dumps(
            {
                "hold": self.hold.value,
                "hold_id": self.hold_id,
                "expires_in_s": None if self.expires_in_s is None else round(self.expires_in_s, 3),
                "released": self.released.value if self.released else None,
                "released_id": self.released_id,
                "alarm": self.alarm,
                "backend": self.backend,
            }
        ).encode()


@dataclass(frozen=True)
class SimCommand:
    """What the sim backend puts on `spot/<robot>/sim` for the graph's simulated robot."""

    seq: int
    action: Action

    def to_json(self) -> bytes:
        return json.dumps({"seq": self.seq, "action": self.action.value}).encode()


class MalformedRequest(ValueError):
    """A payload on the cmd key that is not a valid request.

    `seq` and `action` carry whatever could still be read, so that the caller can ack the seq.
    """

    def __init__(self, why: str, seq: int | None = None, action: Action | None = None):
        super().__init__(why)
        self.seq = seq
        self.action = action


def _read_seq(value: object) -> int | None:
    # bool is a subclass of int in Python, but `true` is no sequence number.
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return value
    return None


def parse_request(payload: bytes) -> Request:
    """Decodes and validates one request; raises MalformedRequest with the reason otherwise.

    Unknown extra fields are ignored, so that the bridge can add fields without breaking this side.
    """
    try:
        message = json.loads(payload.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise MalformedRequest(f"payload is not UTF-8: {err}") from None
    except json.JSONDecodeError as err:
        raise MalformedRequest(f"payload is not JSON: {err}") from None
    if not isinstance(message, dict):
        raise MalformedRequest(f"payload is a JSON {type(message).__name__}, not an object")

    seq = _read_seq(message.get("seq"))
    raw_action = message.get("action")
    try:
        action = Action(raw_action)
    except ValueError:
        action = None
    if seq is None:
        raise MalformedRequest(
            f"missing or invalid seq {message.get('seq')!r} (must be an integer >= 1)",
            action=action,
        )
    if action is None:
        expected = " or ".join(repr(a.value) for a in Action)
        raise MalformedRequest(f"unknown action {raw_action!r} (expected {expected})", seq=seq)

    # The reason is only logged, so a request without one is still served.
    reason = message.get("reason", "")
    if not isinstance(reason, str):
        raise MalformedRequest(f"reason must be a string, got {reason!r}", seq=seq, action=action)
    hold_id = message.get("hold_id")
    if not (isinstance(hold_id, str) and 0 < len(hold_id) <= _HOLD_ID_MAX and hold_id.isprintable()):
        raise MalformedRequest(
            f"hold_id must be 1-{_HOLD_ID_MAX} printable characters, got {hold_id!r}", seq=seq, action=action
        )
    expires = message.get("expires_in_s")
    if action is Action.RESUME:
        expires = None
    elif isinstance(expires, bool) or not isinstance(expires, (int, float)) or not 0 < expires < float("inf"):
        raise MalformedRequest(
            f"{action.value} needs expires_in_s, a number of seconds > 0, got {expires!r}", seq=seq, action=action
        )
    return Request(seq=seq, action=action, reason=reason, hold_id=hold_id, expires_in_s=expires and float(expires))
