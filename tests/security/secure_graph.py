"""What the security tests share: `nighthawk security init` into a fresh directory and a graph run
from it (as examples/culvert-secure.yaml says to), stopped however the test ends."""

import contextlib
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

ROOT = Path(__file__).resolve().parents[2]
NIGHTHAWK = ROOT / "target" / "debug" / "nighthawk"
SECURE_EXAMPLE = ROOT / "examples" / "culvert-secure.yaml"
TIMEOUT_S = 30.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def security_init(work: Path, port: int) -> None:
    if not NIGHTHAWK.is_file():
        pytest.fail(f"{NIGHTHAWK} is missing: build it with `cargo build` (tools/test-all does)")
    subprocess.run([str(NIGHTHAWK), "security", "init", "security", "--robot", "spot", "--port", str(port)],
                   cwd=work, check=True, capture_output=True)


def edited_graph(base: Path, out: Path, edits: list, cwd: Path = ROOT) -> Path:
    """`nighthawk graph base --set …` into `out`: a variant of a repository graph, said as edits."""
    if not NIGHTHAWK.is_file():
        pytest.fail(f"{NIGHTHAWK} is missing: build it with `cargo build` (tools/test-all does)")
    args = [str(NIGHTHAWK), "graph", str(base), "--out", str(out)]
    for edit in edits:
        args += ["--set", edit]
    made = subprocess.run(args, capture_output=True, text=True, timeout=60, cwd=cwd)
    assert made.returncode == 0, made.stderr[-3000:]
    return out


@contextlib.contextmanager
def running_graph(work: Path, graph: Path):
    """`nighthawk run graph` from `work` (the working directory the tests' clients use too, since
    the role configs name `security/…`); yields (process, log)."""
    log = work / "graph.log"
    process = subprocess.Popen([str(NIGHTHAWK), "run", str(graph)], cwd=work, stdout=subprocess.DEVNULL,
                               stderr=open(log, "w"), start_new_session=True)
    previous = os.getcwd()
    os.chdir(work)
    try:
        yield process, log
    finally:
        os.chdir(previous)
        # A graph that failed has exited already: nothing to stop.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)


def wait_for_graph(open_session, process, log: Path):
    """The session once the graph (which loads models, then listens) answers status."""
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        assert process.poll() is None, log.read_text()[-3000:]
        assert time.monotonic() < deadline, f"the graph never answered status: {log.read_text()[-3000:]}"
        try:
            session = open_session()
        except zenoh.ZError:
            time.sleep(0.5)
            continue
        if list(session.get("nighthawk/spot/status", timeout=1.0)):
            return session
        session.close()
