import json

import pytest

from nighthawk_spot.backends import Outcome as BackendOutcome
from nighthawk_spot.messages import (
    Ack,
    Action,
    Holder,
    MalformedRequest,
    Outcome,
    Release,
    Request,
    SimCommand,
    State,
    parse_request,
)
from nighthawk_spot.sidecar import Keys, Sidecar, exposures, zenoh_config


def request_bytes(**fields) -> bytes:
    fields.setdefault("hold_id", "run-1")
    fields.setdefault("expires_in_s", 30)
    return json.dumps(fields).encode()


def test_parses_pause_renew_and_resume():
    assert parse_request(request_bytes(seq=1, action="pause", reason="utility collapsed")) == Request(
        1, Action.PAUSE, "utility collapsed", "run-1", 30.0
    )
    assert parse_request(request_bytes(seq=2, action="renew", expires_in_s=2.5)) == Request(
        2, Action.RENEW, "", "run-1", 2.5
    )
    # A release carries no deadline, whatever it says.
    assert parse_request(request_bytes(seq=42, action="resume", reason="")) == Request(
        42, Action.RESUME, "", "run-1", None
    )


def test_missing_reason_is_served_and_extra_fields_are_ignored():
    assert parse_request(request_bytes(seq=3, action="pause", episode=7)) == Request(3, Action.PAUSE, "", "run-1", 30.0)


@pytest.mark.parametrize(
    "fields, why",
    [
        ({"hold_id": None}, "hold_id must be"),
        ({"hold_id": ""}, "hold_id must be"),
        ({"hold_id": "x" * 129}, "hold_id must be"),
        ({"hold_id": "a\nb"}, "hold_id must be"),
        ({"expires_in_s": None}, "needs expires_in_s"),
        ({"expires_in_s": 0}, "needs expires_in_s"),
        ({"expires_in_s": -1}, "needs expires_in_s"),
        ({"expires_in_s": "10"}, "needs expires_in_s"),
        ({"expires_in_s": True}, "needs expires_in_s"),
    ],
)
def test_a_hold_needs_an_id_and_a_deadline(fields, why):
    with pytest.raises(MalformedRequest, match=why) as caught:
        parse_request(request_bytes(seq=5, action="pause", **fields))
    assert (caught.value.seq, caught.value.action) == (5, Action.PAUSE)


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


def test_ack_state_and_sim_command_json():
    assert json.loads(Ack(5, Action.RESUME, True, "done", "sim", "run-1", Outcome.RELEASED).to_json()) == {
        "seq": 5,
        "action": "resume",
        "ok": True,
        "detail": "done",
        "backend": "sim",
        "hold_id": "run-1",
        "outcome": "released",
    }
    assert json.loads(State(Holder.NIGHTHAWK, "run-2", 4.12345, Release.EXPIRED, "run-1", "late", "sdk").to_json()) == {
        "hold": "nighthawk",
        "hold_id": "run-2",
        "expires_in_s": 4.123,
        "released": "expired",
        "released_id": "run-1",
        "alarm": "late",
        "backend": "sdk",
    }
    assert json.loads(Ack(6, None, False, "bad", "sdk").to_json())["action"] is None
    assert json.loads(SimCommand(7, Action.PAUSE).to_json()) == {"seq": 7, "action": "pause"}


def test_keys_for_robot():
    assert Keys.for_robot("spot") == Keys(
        "spot/spot/cmd", "spot/spot/ack", "spot/spot/sim", "spot/spot/sim/operator", "nighthawk/spot/spot/state"
    )
    for bad in ["", "a/b", "spot*", "x" * 65, "$spot"]:
        with pytest.raises(ValueError):
            Keys.for_robot(bad)


class RecordingBackend:
    name = "test"

    def __init__(self, error: Exception | None = None):
        self.error = error
        self.calls: list[str] = []

    def _do(self, what: str) -> BackendOutcome:
        self.calls.append(what)
        if self.error:
            raise self.error
        return BackendOutcome(True, f"did {what}")

    def pause(self):
        return self._do("pause")

    def resume(self):
        return self._do("resume")

    def operator(self):
        return None

    def release_blocker(self):
        return None

    def close(self) -> None:
        pass


def sidecar(backend) -> Sidecar:
    return Sidecar(session=None, keys=Keys.for_robot("spot"), backend=backend)


def test_process_acks_through_the_keeper_and_backend():
    backend = RecordingBackend()
    ack = sidecar(backend).process(request_bytes(seq=2, action="pause", reason="r"))
    assert ack == Ack(2, Action.PAUSE, True, "did pause; held for 30 s", "test", "run-1", Outcome.HELD)
    assert backend.calls == ["pause"]


def test_process_acks_malformed_requests_with_a_seq_and_drops_the_rest():
    backend = RecordingBackend()
    ack = sidecar(backend).process(request_bytes(seq=3, action="jump"))
    assert ack is not None and (ack.seq, ack.action, ack.ok, ack.backend) == (3, None, False, "test")
    assert "unknown action 'jump'" in ack.detail
    assert sidecar(backend).process(b"garbage") is None
    assert backend.calls == []


def test_process_turns_a_backend_exception_into_a_failed_ack():
    ack = sidecar(RecordingBackend(error=RuntimeError("robot unreachable"))).process(
        request_bytes(seq=8, action="pause")
    )
    assert (ack.seq, ack.ok, ack.outcome, ack.detail) == (8, False, Outcome.FAILED, "RuntimeError: robot unreachable")


@pytest.mark.parametrize(
    "connect, listen, exposed",
    [
        (["tcp/127.0.0.1:7447"], [], []),
        (["tcp/localhost:7447"], ["tcp/[::1]:0"], []),
        (["tcp/10.0.0.5:7447"], [], ["connect tcp/10.0.0.5:7447 (plain, unauthenticated)"]),
        ([], ["tcp/0.0.0.0:7447"], ["listen tcp/0.0.0.0:7447 (plain, unauthenticated)"]),
        (["tls/spot.lab:7447"], [], ["connect tls/spot.lab:7447 (TLS without mutual TLS)"]),
    ],
)
def test_plain_endpoints_off_loopback_are_exposures(connect, listen, exposed):
    assert exposures(zenoh_config(connect, listen)) == exposed


def test_the_default_session_listens_nowhere_and_never_scouts():
    conf = zenoh_config(["tcp/127.0.0.1:7447"], [])
    assert json.loads(conf.get_json("listen/endpoints")) == []
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
