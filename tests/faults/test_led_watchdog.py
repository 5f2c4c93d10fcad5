"""Fault injection: the LED driver's process is SIGKILLed while the LED is on. The reference firmware
(hw-bridge/led/firmware, its host model behind a pty, as the Teensy sits behind /dev/ttyACM0) hears no
more heartbeats and takes the LED to its safe duty within its watchdog time: the LED is never left
at its last duty by a dead NightHawk."""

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

ROOT = Path(__file__).resolve().parents[2]
NIGHTHAWK = ROOT / "target" / "debug" / "nighthawk"
FIRMWARE = ROOT / "hw-bridge" / "led" / "firmware"
WATCHDOG_MS = 500  # led_core.h's default
HEARTBEAT_MS = 200  # hw-bridge/led/src/serial.rs
TOLERANCE_MS = 200  # scheduling on a loaded machine, the model's poll, the reader thread
STATUS = re.compile(r"duty=(\d+) cmd=(\d+) state=(ok|watchdog|derated) rejected=(\d+)")

sys.path.insert(0, str(ROOT / "tests" / "security"))
from secure_graph import edited_graph  # noqa: E402


def test_a_sigkilled_driver_leaves_the_led_at_the_firmware_s_safe_duty(tmp_path, capsys):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc is not on PATH: this test builds the firmware's host model with it")
    model_exe = tmp_path / "host_model"
    subprocess.run([gcc, "-std=c11", "-O1", "-Wall", "-Werror", "-o", str(model_exe),
                    str(FIRMWARE / "host_model.c"), str(FIRMWARE / "led_core.c")], check=True)
    # The driver opens the pty's slave as its serial device; the firmware reads the master.
    master, slave = os.openpty()
    tty.setraw(slave)
    device = os.ttyname(slave)
    model = subprocess.Popen([str(model_exe)], stdin=master, stdout=subprocess.PIPE, text=True)
    statuses: queue.Queue = queue.Queue()

    def read():
        for line in model.stdout:
            match = STATUS.fullmatch(line.strip())
            if match:
                statuses.put((time.monotonic(), int(match.group(1)), match.group(3)))

    threading.Thread(target=read, daemon=True).start()
    graph = edited_graph(ROOT / "dataflow.yaml", tmp_path / "led.yaml", [
        "name=fault-led",
        "camera.params={ mode: lockstep, width: 160, height: 120, fps: 30, seed: 3, pipe_length_m: 60, "
        "exposure_us: 2000 }",
        "!small", "!bridge", "!record", "!live",
        "score.inputs.frames={ source: camera/frames, queue: lossless }",
        # The LED is always at half power or more, so it is on whenever the driver dies.
        "optimize.params={ max_evaluations: 6, n_initial: 3, fps: 30, led_power: [0.5, 0.8], "
        "exposure_us: [100, 30000] }",
        "-optimize.inputs.motion",
        f"actuate.params.led={{ driver: serial, device: \"{device}\", max_power: 0.8, safe_power: 0, "
        "watchdog_ms: 2000 }",
    ])
    nighthawk = subprocess.Popen([str(NIGHTHAWK), "run", str(graph)], stdout=subprocess.DEVNULL,
                                 stderr=open(tmp_path / "graph.log", "w"), start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert time.monotonic() < deadline and nighthawk.poll() is None, \
                (tmp_path / "graph.log").read_text()[-3000:]
            try:
                _, duty, state = statuses.get(timeout=1.0)
            except queue.Empty:
                continue
            if duty >= 128 and state == "ok":
                break
        time.sleep(1.0)  # well past the firmware's watchdog: the driver's heartbeats keep it on
        while not statuses.empty():
            _, duty, state = statuses.get()
            assert duty >= 128 and state == "ok", (duty, state)
        killed = time.monotonic()
        os.killpg(nighthawk.pid, signal.SIGKILL)
    finally:
        if nighthawk.poll() is None:
            os.killpg(nighthawk.pid, signal.SIGKILL)
        nighthawk.wait()
    try:
        while True:
            at, duty, state = statuses.get(timeout=(WATCHDOG_MS + TOLERANCE_MS) / 1000)
            if duty == 0:
                break
    except queue.Empty:
        pytest.fail(f"the LED was still on {WATCHDOG_MS + TOLERANCE_MS} ms after the driver died")
    finally:
        model.terminate()
        model.wait(timeout=5)
        os.close(master)
        os.close(slave)
    assert state == "watchdog", state
    elapsed_ms = (at - killed) * 1000
    with capsys.disabled():
        print(f"\ntime-to-safe after SIGKILL of the LED driver: {elapsed_ms:.0f} ms "
              f"(firmware watchdog {WATCHDOG_MS} ms, heartbeat every {HEARTBEAT_MS} ms)")
    # The last heartbeat came at most HEARTBEAT_MS (+ a service period) before the kill.
    assert WATCHDOG_MS - HEARTBEAT_MS - 100 - 10 <= elapsed_ms <= WATCHDOG_MS + TOLERANCE_MS, elapsed_ms
