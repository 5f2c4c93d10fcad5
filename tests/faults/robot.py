"""The robot path of the fault-injection suite: examples/culvert-spot-sidecar.yaml on a short simulated
culvert, the Spot sidecar (sim backend) beside it, and a Python zenoh peer watching the sidecar's
robot state (`nighthawk/<robot>/spot/state`), an independent reader of that key."""

from __future__ import annotations

import csv
import json
import os
import queue
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[2]
NIGHTHAWK = ROOT / "target" / "debug" / "nighthawk"
SIDECAR = ROOT / "hw-bridge" / "spot" / "sidecar"

sys.path.insert(0, str(ROOT / "tests" / "security"))
from secure_graph import edited_graph  # noqa: E402

# Short episodes on a small camera: every row runs in seconds.
CAMERA = {"mode": "lockstep", "width": 160, "height": 120, "fps": 30, "seed": 5, "exposure_us": 2000,
          "pipe_length_m": 30, "start_before_m": 1.0, "texture_mm": 5}
OPTIMIZE = {"max_evaluations": 12, "n_initial": 4, "fps": 30, "exposure_us": [100, 30000], "initial_led_power": 0.3,
            "initial_exposure_us": 2000, "budget_s": 4, "hold_margin_s": 1, "no_frames_ms": 1000}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def peer(connect: list[str]) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def read_trace(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class Sidecar:
    """hw-bridge/spot/sidecar as a process, its stderr in a file."""

    def __init__(self, work: Path, robot: str, args: list[str]):
        self.log = work / "sidecar.log"
        self.process = subprocess.Popen(
            [str(SIDECAR), "--backend", "sim", "--robot", robot, *args],
            stdout=subprocess.PIPE, stderr=open(self.log, "w"), text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
        )
        ready, _, _ = select.select([self.process.stdout], [], [], 30)
        assert ready and self.process.stdout.readline() == "ready\n", self.text()

    def text(self) -> str:
        return self.log.read_text()

    def stop(self):
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


class Mission:
    """The graph and the sidecar; `states` collects (monotonic time, state) from the sidecar."""

    def __init__(self, work: Path, edits: list[str] = (), optimize: dict = {}, camera: dict = {},
                 sidecar: bool = True, graph_connect: list[str] | None = None):
        self.work = work
        self.robot = f"fault-{uuid.uuid4().hex[:8]}"
        self.graph_port, self.sidecar_port = free_port(), free_port()
        self.trace = work / "trace.csv"
        connect = [f"tcp/127.0.0.1:{self.sidecar_port}"] if graph_connect is None else graph_connect
        zenoh_params = (f'{{ listen: ["tcp/127.0.0.1:{self.graph_port}"], '
                        f'connect: {json.dumps(connect)}, multicast_scouting: false }}')
        self.graph = edited_graph(ROOT / "examples" / "culvert-spot-sidecar.yaml", work / "graph.yaml", [
            f"name=fault{uuid.uuid4().hex[:6]}",
            f"camera.params={json.dumps({**CAMERA, **camera, 'trace': str(self.trace)})}",
            f"optimize.params={json.dumps({**OPTIMIZE, **optimize})}",
            "trigger.params.cooldown_frames=10",
            f"console.params={{ refresh_ms: 0 }}",
            f"bridge.params={{ robot: {self.robot}, zenoh: {zenoh_params} }}",
            f"spot.params={{ robot: {self.robot}, zenoh: {zenoh_params}, ack_timeout_ms: 2000, link_timeout_ms: 1500 }}",
            *edits,
        ])
        self.sidecar = Sidecar(work, self.robot, ["--listen", f"tcp/127.0.0.1:{self.sidecar_port}"]) if sidecar else None
        self.states: queue.Queue[tuple[float, dict]] = queue.Queue()
        self.history: list[tuple[float, dict]] = []
        self.session = peer([f"tcp/127.0.0.1:{self.sidecar_port}"] if sidecar else [])
        self._subscriber = self.session.declare_subscriber(
            f"nighthawk/{self.robot}/spot/state",
            lambda s: self.states.put((time.monotonic(), json.loads(s.payload.to_string()))),
        )
        self.log = work / "graph.log"
        self.process: subprocess.Popen | None = None

    def start(self):
        self.process = subprocess.Popen(
            [str(NIGHTHAWK), "run", str(self.graph)], cwd=self.work, stdout=subprocess.DEVNULL,
            stderr=open(self.log, "w"), start_new_session=True,
            env={**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "info")},
        )
        return self

    def graph_log(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def wait_state(self, condition, timeout_s: float, what: str) -> tuple[float, dict]:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            assert left > 0, (f"timed out waiting for {what}; last states {self.history[-3:]}\n"
                              f"graph log:\n{self.graph_log()[-3000:]}\n"
                              f"sidecar log:\n{self.sidecar.text()[-2000:] if self.sidecar else ''}")
            try:
                at, state = self.states.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            self.history.append((at, state))
            if condition(state):
                return at, state

    def put_operator(self, condition: dict):
        """The simulated operator (the sim backend's stand-in for the tablet)."""
        self.session.put(f"spot/{self.robot}/sim/operator", json.dumps(condition))

    def command_optimize(self):
        self.session.put(f"nighthawk/{self.robot}/cmd/optimize", "{}")

    def kill_graph(self):
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()

    def stop_graph(self):
        """Ctrl-C: the graph stops in order (and its trace is flushed)."""
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.kill_graph()

    def stop(self):
        self.stop_graph()
        if self.sidecar:
            self.sidecar.stop()
        if not self.session.is_closed():
            self.session.close()


def holding(state: dict) -> bool:
    return state["hold"] == "nighthawk"


def wait_until(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


class Proxy:
    """A TCP relay on `port` to `target`: the link between the graph and the sidecar, to be cut."""

    def __init__(self, port: int, target: int):
        self.port, self.target = port, target
        self._sockets: list[socket.socket] = []
        self._lock = threading.Lock()
        self.restore()

    def restore(self):
        self._server = socket.create_server(("127.0.0.1", self.port), reuse_port=False)
        self._server.settimeout(0.2)
        self._open = True
        threading.Thread(target=self._accept, args=(self._server,), daemon=True).start()

    def _accept(self, server: socket.socket):
        while self._open:
            try:
                client, _ = server.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                client.close()
                continue
            with self._lock:
                self._sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(a: socket.socket, b: socket.socket):
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.close()
            except OSError:
                pass

    def cut(self):
        self._open = False
        self._server.close()
        with self._lock:
            for s in self._sockets:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()
            self._sockets.clear()
