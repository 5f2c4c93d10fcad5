"""The deployment files (deploy/, docs/deploy-jetson.md): the systemd unit passes systemd's own check,
and the udev rules say what the guide says they do."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "deploy" / "nighthawk.service"
RULES = ROOT / "deploy" / "99-nighthawk.rules"


def test_the_unit_passes_systemd_analyze_verify(tmp_path):
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.fail("systemd-analyze is missing: apt-get install systemd")
    # On this machine nothing is installed under /opt/nighthawk: point the unit at a real executable
    # and a real directory, and check everything else as written.
    text = UNIT.read_text()
    exe = tmp_path / "nighthawk"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    text = text.replace("/opt/nighthawk/nighthawk ", f"{exe} ").replace("WorkingDirectory=/opt/nighthawk",
                                                                       f"WorkingDirectory={tmp_path}")
    unit = tmp_path / "nighthawk.service"
    unit.write_text(text)
    done = subprocess.run([analyze, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    problems = [line for line in (done.stdout + done.stderr).splitlines()
                if "nighthawk.service" in line or "Unknown" in line]
    assert done.returncode == 0 and not problems, done.stdout + done.stderr


def test_the_unit_restarts_on_failure_stops_like_ctrl_c_and_logs_to_journald():
    keys = dict(line.split("=", 1) for line in UNIT.read_text().splitlines() if re.match(r"^[A-Za-z]+=", line))
    assert keys["Restart"] == "on-failure"
    assert keys["KillSignal"] == "SIGINT", "the graph's orderly stop: LED safe, hold released"
    assert keys["StandardOutput"] == keys["StandardError"] == "journal"
    assert keys["ExecStart"].split()[1:] == ["run", "/opt/nighthawk/examples/blackfly-aravis.yaml"]
    assert (ROOT / "examples" / "blackfly-aravis.yaml").is_file()


def test_the_udev_rules_give_the_led_and_the_camera_their_groups():
    rules = [line for line in RULES.read_text().splitlines() if line and not line.startswith("#")]
    pair = re.compile(r'^[A-Z_]+(\{[A-Za-z_]+\})?(==|=|\+=|:=)"[^"]*"$')
    for rule in rules:
        assert all(pair.match(field.strip()) for field in rule.split(",")), rule
    led = next(r for r in rules if 'ATTRS{idVendor}=="16c0"' in r)
    assert 'SUBSYSTEM=="tty"' in led and 'GROUP="dialout"' in led and 'SYMLINK+="nighthawk-led"' in led
    camera = next(r for r in rules if 'ATTRS{idVendor}=="1e10"' in r)
    assert 'GROUP="plugdev"' in camera
    groups = next(line for line in UNIT.read_text().splitlines() if line.startswith("SupplementaryGroups="))
    assert set(groups.split("=", 1)[1].split()) == {"dialout", "plugdev"}
