import json

import pytest

from nighthawk_spot.backends import Outcome
from nighthawk_spot.messages import Ack, Action, MalformedRequest, Request, SimCommand, parse_request
from nighthawk_spot.sidecar import Keys, Sidecar


def request_bytes(**fields) -> bytes:
    return json.dumps(fields).encode()


def test_parses_pause_and_resume():
    assert parse_request(request_bytes(seq=1, action="pause", reason="utility collapsed")) == Request(
        1, Action.PAUSE, "utility collapsed"
    )
    assert parse_request(request_bytes(seq=42, action="resume", reason="")) == Request(42, Action.RESUME, "")


def test_missing_reason_is_served_and_extra_fields_are_ignored():
    assert parse_request(request_bytes(seq=3, action="pause", episode=7)) == Request(3, Action.PAUSE, "")


@pytest.mark.parametrize(
    "payload, why",
    [
        (b"\xff\xfe", "not UTF-8"),
        (b"pause please", "not JSON"),
        (b"", "not JSON"),
        (b"[1, 2]", "JSON list"),
        (b'"pause"', "JSON str"),
        (request_bytes(action="pause"), "invalid seq None"),
        (request_bytes(seq=0, action="pause"), "invalid seq 0"),
        (request_bytes(seq=-4, action="pause"), "invalid seq -4"),
        (request_bytes(seq="5", action="pause"), "invalid seq '5'"),
        (request_bytes(seq=True, action="pause"), "invalid seq True"),
        (request_bytes(seq=2.0, action="pause"), "invalid seq 2.0"),
    ],
)
def test_malformed_without_a_readable_seq(payload, why):
    with pytest.raises(MalformedRequest, match=why) as caught:
        parse_request(payload)
    assert caught.value.seq is None


def test_invalid_seq_still_reports_the_action():
    with pytest.raises(MalformedRequest) as caught:
        parse_request(request_bytes(seq=0, action="resume"))
    assert caught.value.action is Action.RESUME


@pytest.mark.parametrize("action", ["jump", "PAUSE", None, 1])
def test_unknown_action_keeps_the_seq(action):
    with pytest.raises(MalformedRequest, match="unknown action") as caught:
        parse_request(request_bytes(seq=9, action=action))
    assert (caught.value.seq, caught.value.action) == (9, None)


def test_reason_must_be_text():
    with pytest.raises(MalformedRequest, match="reason must be a string") as caught:
        parse_request(request_bytes(seq=4, action="pause", reason=["dark"]))
    assert (caught.value.seq, caught.value.action) == (4, Action.PAUSE)


def test_ack_and_sim_command_json():
    assert json.loads(Ack(5, Action.RESUME, True, "done", "sim").to_json()) == {
        "seq": 5,
        "action": "resume",
        "ok": True,
        "detail": "done",
        "backend": "sim",
    }
    assert json.loads(Ack(6, None, False, "bad", "sdk").to_json())["action"] is None
    assert json.loads(SimCommand(7, Action.PAUSE).to_json()) == {"seq": 7, "action": "pause"}


def test_keys_for_robot():
    assert Keys.for_robot("spot") == Keys("spot/spot/cmd", "spot/spot/ack", "spot/spot/sim")
    for bad in ["", "a/b", "spot*", "x" * 65, "$spot"]:
        with pytest.raises(ValueError):
            Keys.for_robot(bad)


class RecordingBackend:
    name = "test"

    def __init__(self, error: Exception | None = None):
        self.error = error
        self.requests: list[Request] = []

    def handle(self, request: Request) -> Outcome:
        self.requests.append(request)
        if self.error:
            raise self.error
        return Outcome(True, f"did {request.action.value}")

    def close(self) -> None:
        pass


def sidecar(backend) -> Sidecar:
    return Sidecar(session=object(), keys=Keys.for_robot("spot"), backend=backend)


def test_process_acks_through_the_backend():
    backend = RecordingBackend()
    ack = sidecar(backend).process(request_bytes(seq=2, action="pause", reason="r"))
    assert ack == Ack(2, Action.PAUSE, True, "did pause", "test")
    assert backend.requests == [Request(2, Action.PAUSE, "r")]


def test_process_acks_malformed_requests_with_a_seq_and_drops_the_rest():
    backend = RecordingBackend()
    ack = sidecar(backend).process(request_bytes(seq=3, action="jump"))
    assert ack is not None and (ack.seq, ack.action, ack.ok, ack.backend) == (3, None, False, "test")
    assert "unknown action 'jump'" in ack.detail
    assert sidecar(backend).process(b"garbage") is None
    assert backend.requests == []


def test_process_turns_a_backend_exception_into_a_failed_ack():
    ack = sidecar(RecordingBackend(error=RuntimeError("robot unreachable"))).process(
        request_bytes(seq=8, action="resume")
    )
    assert ack == Ack(8, Action.RESUME, False, "RuntimeError: robot unreachable", "test")
