"""Real zenoh round trips: a graph-side session on a free localhost port, and the sidecar connected to
it, first in-process and then as the `sidecar` executable the Rust tests spawn."""

import json
import os
import queue
import select
import signal
import socket
import subprocess
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from nighthawk_spot.backends import SimBackend
from nighthawk_spot.sidecar import Keys, Sidecar, json_publisher, zenoh_config

SIDECAR = Path(__file__).resolve().parents[1] / "sidecar"
TIMEOUT_S = 5.0
HANDSHAKE_SEQ = 1_000_000


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Graph:
    """The graph's side of the protocol: puts requests, collects acks and sim commands."""

    def __init__(self, robot: str):
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.keys = Keys.for_robot(robot)
        self.session = zenoh.open(zenoh_config(connect=[], listen=[self.endpoint]))
        self.acks: queue.Queue[dict] = queue.Queue()
        self.sims: queue.Queue[dict] = queue.Queue()
        self._sim_seen = 0
        self._subscribers = [
            self.session.declare_subscriber(
                self.keys.ack, lambda s: self.acks.put(json.loads(s.payload.to_string()))
            ),
            self.session.declare_subscriber(self.keys.sim, self._on_sim),
        ]
        self.cmd = self.session.declare_publisher(self.keys.cmd)

    def _on_sim(self, sample):
        # As robot/spot does: the sidecar restates its last command, a seq seen is no news.
        command = json.loads(sample.payload.to_string())
        if command["seq"] > self._sim_seen:
            self._sim_seen = command["seq"]
            self.sims.put(command)

    def wait_for_sidecar(self):
        """Returns once requests reach the sidecar and its acks reach us.

        `ready` only says that the sidecar's subscriber is declared, and even the publisher's
        matching_status turns true a moment before puts are routed (with zenoh 1.10.2 about one put
        in ten right after it was lost here). A request with a seq but no valid action is the one
        message that proves both directions without moving the robot, so it is re-sent until acked
        (next_ack skips the acks of the copies).
        """
        deadline = time.monotonic() + TIMEOUT_S
        while not self.cmd.matching_status:
            assert time.monotonic() < deadline, "the sidecar's subscriber never reached the graph"
            time.sleep(0.01)
        while True:
            self.put({"seq": HANDSHAKE_SEQ, "action": "handshake"})
            try:
                if self.acks.get(timeout=0.2)["seq"] == HANDSHAKE_SEQ:
                    break
            except queue.Empty:
                assert time.monotonic() < deadline, "no ack from the sidecar"

    def next_ack(self) -> dict:
        while (ack := next_message(self.acks))["seq"] == HANDSHAKE_SEQ:
            pass
        return ack

    def put(self, payload: bytes | dict):
        self.cmd.put(json.dumps(payload).encode() if isinstance(payload, dict) else payload)

    def close(self):
        self.session.close()


def next_message(messages: queue.Queue) -> dict:
    return messages.get(timeout=TIMEOUT_S)


@pytest.fixture
def graph():
    # A robot id of its own, so that no other zenoh peer on this machine can cross the test.
    g = Graph(f"test-{uuid.uuid4().hex[:8]}")
    yield g
    g.close()


@pytest.fixture
def sidecar(graph):
    session = zenoh.open(zenoh_config(connect=[graph.endpoint], listen=[]))
    stop, ready = threading.Event(), threading.Event()
    backend = SimBackend(json_publisher(session), graph.keys.sim)
    thread = threading.Thread(target=Sidecar(session, graph.keys, backend).serve, args=(stop, ready.set))
    thread.start()
    assert ready.wait(TIMEOUT_S)
    graph.wait_for_sidecar()
    yield thread
    stop.set()
    thread.join(TIMEOUT_S)
    session.close()


def test_pause_request_reaches_the_sim_and_is_acked(graph, sidecar):
    graph.put({"seq": 1, "action": "pause", "hold_id": "run-1", "expires_in_s": 30, "reason": "utility collapsed"})
    assert next_message(graph.sims) == {"seq": 1, "action": "pause"}
    assert graph.next_ack() == {
        "seq": 1,
        "action": "pause",
        "ok": True,
        "detail": f"sent pause to the simulated robot on {graph.keys.sim}; held for 30 s",
        "backend": "sim",
        "hold_id": "run-1",
        "outcome": "held",
    }
    graph.put({"seq": 2, "action": "resume", "hold_id": "run-1", "reason": "episode done"})
    assert next_message(graph.sims) == {"seq": 2, "action": "resume"}
    ack = graph.next_ack()
    assert (ack["seq"], ack["outcome"]) == (2, "released")


def test_garbage_is_refused_and_serving_goes_on(graph, sidecar):
    graph.put(b"\x00\xff not even text")
    graph.put(b'{"action": "pause"}')
    graph.put({"seq": 7, "action": "sit"})
    graph.put({"seq": 8, "action": "pause", "hold_id": "run-1", "expires_in_s": 5})

    # Requests are served in order; the first two had no seq to ack.
    refused = graph.next_ack()
    assert (refused["seq"], refused["ok"], refused["action"]) == (7, False, None)
    assert "unknown action 'sit'" in refused["detail"]
    served = graph.next_ack()
    assert (served["seq"], served["ok"]) == (8, True)
    assert next_message(graph.sims) == {"seq": 1, "action": "pause"}
    assert graph.sims.empty()
    assert sidecar.is_alive()


def read_line(stream, timeout_s: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout_s)
    assert ready, "no line from the sidecar in time"
    return stream.readline()


def test_sidecar_executable_serves_and_stops_on_sigterm(graph):
    robot = graph.keys.cmd.split("/")[1]
    process = subprocess.Popen(
        [str(SIDECAR), "--backend", "sim", "--robot", robot, "--connect", graph.endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert read_line(process.stdout, 2 * TIMEOUT_S) == "ready\n"
        graph.wait_for_sidecar()
        graph.put({"seq": 1, "action": "pause", "hold_id": "run-1", "expires_in_s": 30, "reason": "from a test"})
        assert graph.next_ack()["ok"] is True
        assert next_message(graph.sims) == {"seq": 1, "action": "pause"}
        process.send_signal(signal.SIGTERM)
        assert process.wait(TIMEOUT_S) == 0
        # The hold it still had is released on the way out, not left to its deadline.
        assert next_message(graph.sims) == {"seq": 2, "action": "resume"}
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    log = process.stderr.read()
    assert "request seq=1 pause hold run-1 (reason: from a test)" in log
    assert "ack seq=1 ok=True" in log
    assert log.rstrip().endswith("stopped")
