"""The LED firmware core, built with gcc and sanitizers: its unit test on a fake clock, and the
host model driven through a real pty the way the `serial` driver drives the Teensy."""

import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CFLAGS = ["-std=c11", "-O1", "-g", "-Wall", "-Wextra", "-Werror",
          "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
WATCHDOG_MS = 500  # the default in led_core.h, which these tests check
# Scheduling on a loaded CI machine, the model's 5 ms poll and the reader thread, all together.
TOLERANCE_MS = 150
# Small derating values so a test takes a second, not a minute.
FAST = {"LED_DERATE_ABOVE_DUTY": 200, "LED_DERATE_AFTER_MS": 300, "LED_DERATE_TO_DUTY": 100}
STATUS = re.compile(r"duty=(\d+) cmd=(\d+) state=(ok|watchdog|derated) rejected=(\d+)")


@pytest.fixture(scope="session")
def build(tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is not on PATH: the LED firmware tests compile the C core with it "
                    "(Debian: apt-get install gcc)", pytrace=False)
    out = tmp_path_factory.mktemp("led-firmware")
    jobs = {}
    variants = [("test_core", "test_core.c", {}), ("test_core_fast", "test_core.c", FAST),
                ("host_model", "host_model.c", {}), ("host_model_fast", "host_model.c", FAST)]
    for name, main, defines in variants:
        command = [gcc, *CFLAGS, *(f"-D{k}={v}u" for k, v in defines.items()), "-o", str(out / name),
                   str(HERE / main), str(HERE / "led_core.c")]
        jobs[name] = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for name, job in jobs.items():
        if job.wait() != 0:
            pytest.fail(f"gcc failed for {name}:\n{job.stdout.read()}", pytrace=False)
    return out


class Model:
    """host_model on a pty's slave; the test holds the master, as the driver holds the tty."""

    def __init__(self, exe, *args):
        self.master, slave = os.openpty()
        tty.setraw(slave)  # before the model starts, so no byte ever meets a cooked line discipline
        self.proc = subprocess.Popen([str(exe), *args, os.ttyname(slave)], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        os.close(slave)
        self.lines = queue.Queue()
        self.seen = []  # (monotonic time, status) of every line
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        self.wait(lambda s: True)  # the first line: the model is up

    def _read(self):
        for line in self.proc.stdout:
            received = time.monotonic()
            match = STATUS.fullmatch(line.rstrip("\n"))
            if match is None:  # reported by _keep, in the test's thread
                self.lines.put((received, line))
                continue
            duty, cmd, state, rejected = match.groups()
            status = dict(duty=int(duty), cmd=int(cmd), state=state, rejected=int(rejected))
            self.lines.put((received, status))

    def write(self, data):
        view = memoryview(data)
        while view:
            view = view[os.write(self.master, view):]
        return time.monotonic()

    def wait(self, predicate, timeout=2.0):
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                seen = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self._keep(seen)
            if predicate(seen[1]):
                return seen
        last = self.seen[-1][1] if self.seen else "nothing"
        pytest.fail(f"no matching status line within {timeout} s; last: {last}; model rc: {self.proc.poll()}")

    def _keep(self, seen):
        if isinstance(seen[1], str):
            pytest.fail(f"not a status line: {seen[1]!r}")
        self.seen.append(seen)

    def since(self, start, until=float("inf")):
        """The statuses received in [start, until), including those nobody waited for yet."""
        while not self.lines.empty():
            self._keep(self.lines.get())
        return [s for t, s in self.seen if start <= t < until]

    def close(self):
        if self.master is not None:
            os.close(self.master)
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=5)
        self.reader.join(timeout=5)
        errors = self.proc.stderr.read()
        # A sanitizer finding kills the model; say what it found.
        assert "runtime error" not in errors and "Sanitizer" not in errors, errors


@pytest.fixture
def model(build):
    models = []

    def start(name="host_model", *args):
        models.append(Model(build / name, *args))
        return models[-1]

    yield start
    for m in models:
        m.close()


def say(capsys, message):
    with capsys.disabled():
        print(f"\n{message}")


@pytest.mark.parametrize("name", ["test_core", "test_core_fast"])
def test_core_unit_with_a_fake_clock(build, name):
    run = subprocess.run([str(build / name)], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0, run.stderr + run.stdout
    assert run.stdout.startswith("core ok")


def test_boots_dark_and_applies_duties(model):
    m = model()
    assert m.seen[0][1] == dict(duty=0, cmd=0, state="watchdog", rejected=0)
    for duty in [17, 255, 0, 128]:
        m.write(f"{duty}\n".encode())
        m.wait(lambda s: s == dict(duty=duty, cmd=duty, state="ok", rejected=0))
    m.write(b"64\r\n")
    m.wait(lambda s: s["duty"] == 64 and s["rejected"] == 0)


def test_malformed_and_overlong_lines_are_rejected_without_changing_the_duty(model):
    m = model()
    m.write(b"100\n")
    m.wait(lambda s: s["duty"] == 100)
    start = time.monotonic()
    bad = [b"256\n", b"999\n", b"1000\n", b"0012\n", b"-1\n", b" 7\n", b"7 \n", b"\n", b"1\r2\n", b"12a\n",
           b"\x00\xff\n", b"9" * 20000 + b"\n", bytes(range(11, 256)) * 40 + b"\n"]
    m.write(b"".join(bad))
    m.write(b"50\n")
    applied, _ = m.wait(lambda s: s["duty"] == 50)
    assert all(s["duty"] == 100 for s in m.since(start, applied)), m.since(start, applied)
    m.wait(lambda s: s["rejected"] == len(bad))  # in the next periodic line
    # Rejected lines are no heartbeat: the watchdog fires as if they were not there.
    last = m.write(b"50\n")
    for _ in range(7):
        m.write(b"5x\n")
        time.sleep(0.1)
    safe_at, status = m.wait(lambda s: s["duty"] != 50)
    assert status["state"] == "watchdog"
    assert WATCHDOG_MS - 5 <= (safe_at - last) * 1000 <= WATCHDOG_MS + TOLERANCE_MS


def test_watchdog_reaches_the_safe_duty_in_time_and_the_next_line_recovers(model, capsys):
    m = model()
    m.write(b"200\n")
    m.wait(lambda s: s["duty"] == 200)
    last = m.write(b"200\n")
    safe_at, status = m.wait(lambda s: s["duty"] != 200)
    assert status["duty"] == 0 and status["state"] == "watchdog", status
    elapsed = (safe_at - last) * 1000
    say(capsys, f"time-to-safe after the last line: {elapsed:.0f} ms "
                f"(watchdog {WATCHDOG_MS} ms + tolerance {TOLERANCE_MS} ms)")
    assert WATCHDOG_MS - 5 <= elapsed <= WATCHDOG_MS + TOLERANCE_MS
    sent = m.write(b"90\n")
    back_at, status = m.wait(lambda s: s["duty"] != 0)
    assert status == dict(duty=90, cmd=90, state="ok", rejected=0)
    assert back_at - sent < 0.1


def test_heartbeats_keep_it_on_across_the_millis_wrap(model):
    # millis() starts 400 ms before 2^32, so the heartbeats straddle the wrap.
    m = model("host_model", "-s", str(2**32 - 400))
    m.write(b"180\n")
    m.wait(lambda s: s["duty"] == 180)
    start = time.monotonic()
    for _ in range(6):
        time.sleep(0.2)
        last = m.write(b"180\n")
    safe_at, _ = m.wait(lambda s: s["duty"] != 180)
    kept = m.since(start, safe_at)
    assert all(s["duty"] == 180 and s["state"] == "ok" for s in kept), kept
    assert len(kept) >= 10  # a line at least every 100 ms
    assert WATCHDOG_MS - 5 <= (safe_at - last) * 1000 <= WATCHDOG_MS + TOLERANCE_MS


def test_derating_after_continuous_time_above_the_threshold(model):
    m = model("host_model_fast")
    after = FAST["LED_DERATE_AFTER_MS"]
    to = FAST["LED_DERATE_TO_DUTY"]

    def beat(duty, seconds):
        for _ in range(round(seconds / 0.1)):
            m.write(f"{duty}\n".encode())
            time.sleep(0.1)

    high = m.write(b"255\n")
    m.wait(lambda s: s["duty"] == 255)
    beats = threading.Thread(target=beat, args=(255, 0.8))
    beats.start()
    derated_at, status = m.wait(lambda s: s["duty"] != 255)
    assert status == dict(duty=to, cmd=255, state="derated", rejected=0)
    assert after - 5 <= (derated_at - high) * 1000 <= after + TOLERANCE_MS
    beats.join()  # the high heartbeats went on, and it stayed derated
    assert all(s["duty"] == to for s in m.since(derated_at)) and len(m.since(derated_at)) >= 5
    m.write(f"{to + 50}\n".encode())
    m.wait(lambda s: s["cmd"] == to + 50)
    assert m.seen[-1][1]["duty"] == to
    m.write(f"{to - 20}\n".encode())
    m.wait(lambda s: s == dict(duty=to - 20, cmd=to - 20, state="ok", rejected=0))
    m.write(b"255\n")
    m.wait(lambda s: s["duty"] == 255 and s["state"] == "ok")


CHILD = """
import os, sys, time
fd = int(sys.argv[1])
while True:
    os.write(fd, b"150\\n")
    time.sleep(0.1)
"""


def test_sigkilled_writer_leaves_the_led_safe_within_the_watchdog(model, capsys):
    m = model()
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(m.master)], pass_fds=[m.master])
    try:
        os.close(m.master)  # the child is now the only writer, like the driver process
        m.master = None
        m.wait(lambda s: s["duty"] == 150)
        start = time.monotonic()
        time.sleep(0.7)  # longer than the watchdog: only the child's heartbeats keep it on
        assert all(s["duty"] == 150 for s in m.since(start))
        killed = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait()
    safe_at, status = m.wait(lambda s: s["duty"] != 150)
    assert status["duty"] == 0 and status["state"] == "watchdog", status
    elapsed = (safe_at - killed) * 1000
    say(capsys, f"time-to-safe after SIGKILL of the writer: {elapsed:.0f} ms "
                f"(its last line came at most 100 ms before)")
    assert WATCHDOG_MS - 100 - 5 <= elapsed <= WATCHDOG_MS + TOLERANCE_MS
