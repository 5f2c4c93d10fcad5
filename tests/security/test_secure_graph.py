"""examples/culvert-secure.yaml, run as its header says (`nighthawk security init security --robot
spot`, then the graph from that directory), against an independent Zenoh client: Python
eclipse-zenoh with the role configs `security init` wrote, unchanged but for the port.

What must hold: without a certificate, or over plain TCP, nothing connects; the viewer sees
telemetry and status but its commands change nothing; the operator's commands are applied; and
the robot's pause/resume is acknowledged by the sidecar's certificate and by no other."""

import json
import os
import queue
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from secure_graph import NIGHTHAWK, ROOT, SECURE_EXAMPLE, free_port, running_graph, security_init, wait_for_graph

SIDECAR = ROOT / "hw-bridge" / "spot" / "sidecar"


class Secure:
    def __init__(self, work: Path, port: int):
        self.work, self.port = work, port

    def config(self, role: str, **replace) -> zenoh.Config:
        """A role's config as `security init` wrote it (paths relative to `work`)."""
        conf = zenoh.Config.from_file(str(self.work / "security" / f"{role}.json5"))
        for key, value in replace.items():
            conf.insert_json5(key, json.dumps(value))
        return conf

    def open(self, role: str, **replace):
        # Paths inside the config are relative to the directory it is used from.
        os.chdir(self.work)
        return zenoh.open(self.config(role, **replace))


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    work = tmp_path_factory.mktemp("secure")
    port = free_port()
    security_init(work, port)
    secure = Secure(work, port)
    with running_graph(work, SECURE_EXAMPLE) as (process, log):
        wait_for_graph(lambda: secure.open("viewer"), process, log).close()
        yield secure


def status(session) -> dict:
    replies = list(session.get("nighthawk/spot/status", timeout=3.0))
    assert replies and replies[0].ok is not None, "no status reply"
    return json.loads(replies[0].ok.payload.to_string())


def collect(session, key: str, seconds: float) -> list[dict]:
    got: queue.Queue = queue.Queue()
    subscriber = session.declare_subscriber(key, lambda s: got.put(json.loads(s.payload.to_string())))
    time.sleep(seconds)
    subscriber.undeclare()
    return list(got.queue)


def test_without_a_certificate_nothing_connects(graph):
    with pytest.raises(zenoh.ZError):
        graph.open("viewer", **{"transport/link/tls/connect_certificate": None,
                                "transport/link/tls/connect_private_key": None})


def test_a_plain_tcp_client_is_refused(graph):
    with pytest.raises(zenoh.ZError):
        graph.open("viewer", **{"connect/endpoints": [f"tcp/127.0.0.1:{graph.port}"],
                                "transport/link/protocols": ["tcp"]})


def test_a_certificate_from_another_ca_is_refused(graph, tmp_path):
    security_init(tmp_path, graph.port)
    os.chdir(tmp_path)
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh.Config.from_file(str(tmp_path / "security" / "operator.json5")))


def test_the_viewer_sees_telemetry_and_status_but_its_commands_change_nothing(graph):
    viewer = graph.open("viewer")
    try:
        samples = collect(viewer, "nighthawk/spot/telemetry/score", 2.0)
        assert samples, "no telemetry for the viewer"
        before = status(viewer)
        replies = collect_while(viewer, "nighthawk/spot/telemetry/command", lambda: (
            viewer.put("nighthawk/spot/cmd/params", json.dumps({"epsilon_rel": 0.31})),
            list(viewer.get("nighthawk/spot/cmd/optimize", payload="{}", timeout=1.0)),
        ))
        assert not [r for r in replies if r.get("command") in ("params", "optimize")], replies
        after = status(viewer)
        assert after["commands_accepted"] == before["commands_accepted"]
        assert after["commands_rejected"] == before["commands_rejected"]
    finally:
        viewer.close()


def collect_while(session, key: str, action, settle_s: float = 2.0) -> list[dict]:
    got: queue.Queue = queue.Queue()
    subscriber = session.declare_subscriber(key, lambda s: got.put(json.loads(s.payload.to_string())))
    time.sleep(0.5)
    action()
    time.sleep(settle_s)
    subscriber.undeclare()
    return list(got.queue)


def test_the_operator_s_command_is_applied(graph):
    operator = graph.open("operator")
    try:
        before = status(operator)["commands_accepted"]
        replies = list(operator.get("nighthawk/spot/cmd/params", payload=json.dumps({"epsilon_rel": 0.31}),
                                    timeout=5.0))
        assert replies and replies[0].ok is not None, "no reply to the operator's command"
        reply = json.loads(replies[0].ok.payload.to_string())
        assert reply["ok"] and "epsilon_rel" in reply["detail"], reply
        assert status(operator)["commands_accepted"] == before + 1
    finally:
        operator.close()


def pause_acknowledged(graph, sidecar_role: str) -> list[dict]:
    """Runs the sidecar with `sidecar_role`'s config, forces an episode (its pause goes to the
    sidecar) and returns the robot telemetry seen meanwhile."""
    sidecar = subprocess.Popen([str(SIDECAR), "--backend", "sim", "--zenoh-config",
                                f"security/{sidecar_role}.json5"], cwd=graph.work,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    operator = graph.open("operator")
    try:
        assert sidecar.stdout.readline().strip() == "ready", sidecar.stderr.read()
        time.sleep(1.0)
        robot = collect_while(operator, "nighthawk/spot/telemetry/robot", lambda: list(
            operator.get("nighthawk/spot/cmd/optimize", payload=json.dumps({"reason": "security test"}),
                         timeout=5.0)), settle_s=6.0)
        return robot
    finally:
        operator.close()
        os.killpg(sidecar.pid, signal.SIGTERM)
        sidecar.wait(timeout=10)


def test_only_the_sidecar_s_certificate_acknowledges_pause_and_resume(graph):
    impostor = pause_acknowledged(graph, "operator")
    assert impostor, "no robot telemetry: the forced episode sent no pause"
    assert not [r for r in impostor if r.get("acknowledged") is True], impostor
    genuine = pause_acknowledged(graph, "sidecar")
    assert [r for r in genuine if r.get("acknowledged") is True and r.get("action") == "pause"], genuine


def test_nighthawk_monitor_and_command_use_the_role_configs(graph):
    def nighthawk(*args, timeout=60):
        return subprocess.run([str(NIGHTHAWK), *args], cwd=graph.work, capture_output=True, text=True,
                              timeout=timeout)
    monitor = nighthawk("monitor", "--zenoh-config", "security/viewer.json5", "--json", "--count", "3")
    assert monitor.returncode == 0 and len(monitor.stdout.splitlines()) == 3, monitor.stderr
    status = nighthawk("command", "status", "--zenoh-config", "security/viewer.json5", "--timeout-s", "10")
    assert status.returncode == 0 and json.loads(status.stdout)["robot"] == "spot", status.stderr
    refused = nighthawk("command", "params", '{"epsilon_rel": 0.3}', "--zenoh-config", "security/viewer.json5",
                        "--timeout-s", "3")
    assert refused.returncode != 0 and "no reply" in refused.stderr, refused.stderr
    applied = nighthawk("command", "params", '{"epsilon_rel": 0.3}', "--zenoh-config", "security/operator.json5",
                        "--timeout-s", "10")
    assert applied.returncode == 0 and json.loads(applied.stdout)["ok"] is True, applied.stderr
