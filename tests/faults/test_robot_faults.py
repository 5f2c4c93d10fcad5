"""Fault injection on the robot path, with the Spot sidecar's sim backend: each test is one row of the
README's fault table, and prints the time to safe it measured."""

import os
import re
import signal
import subprocess
import time

import pytest

from robot import SIDECAR, Mission, holding, read_trace, wait_until


@pytest.fixture
def mission(tmp_path):
    made = []

    def make(**kwargs) -> Mission:
        made.append(Mission(tmp_path, **kwargs))
        return made[-1]

    yield make
    for m in made:
        m.stop()


def report(capsys, row: str, measured: str):
    with capsys.disabled():
        print(f"\n{row}: {measured}")


def test_sigkill_of_the_graph_during_a_hold_is_released_by_expiry(mission, capsys):
    m = mission().start()
    _, held = m.wait_state(holding, 60, "NightHawk's hold")
    hold_id = held["hold_id"]
    time.sleep(0.3)
    killed = time.monotonic()
    at_kill = m.history[-1][1]["expires_in_s"] if holding(m.history[-1][1]) else held["expires_in_s"]
    m.kill_graph()
    released_at, state = m.wait_state(lambda s: s["released_id"] == hold_id, 30, "the hold's release")
    assert state["released"] == "expired" and state["hold"] == "none"
    assert "expired unrenewed" in state["alarm"]
    elapsed = released_at - killed
    report(capsys, "SIGKILL of nighthawk run during a hold", f"released by expiry {elapsed:.2f} s after the kill "
           f"(deadline {at_kill:.2f} s away at the kill)")
    assert elapsed <= at_kill + 1.0


def optimize_pid(graph) -> int:
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            args = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        if b"node" in args and b"optimize" in args and str(graph).encode() in args:
            return int(pid)
    raise AssertionError("no isolated optimize process")


def test_sigkill_of_an_isolated_optimize_then_its_restart_runs_the_next_episode(mission, capsys):
    m = mission(edits=["optimize.process=isolated", "optimize.restart=on-failure",
                       "trigger.params.episode_timeout_ms=6000"]).start()
    _, held = m.wait_state(holding, 60, "NightHawk's hold")
    first = held["hold_id"]
    os.kill(optimize_pid(m.graph), signal.SIGKILL)
    killed = time.monotonic()
    released_at, state = m.wait_state(lambda s: s["released_id"] == first, 30, "the dead episode's release")
    assert state["released"] == "expired"
    # The trigger gives up on the dead episode and takes the next request.
    deadline = time.monotonic() + 40
    while True:
        m.command_optimize()
        try:
            _, state = m.wait_state(lambda s: holding(s) and s["hold_id"] != first, 1.0, "a new hold")
            break
        except AssertionError:
            assert time.monotonic() < deadline, m.graph_log()[-3000:]
    second = state["hold_id"]
    done_at, state = m.wait_state(lambda s: s["released_id"] == second, 30, "the new episode's end")
    assert state["released"] == "resume", state
    assert "starting it again" in m.graph_log()
    report(capsys, "SIGKILL of an isolated optimize", f"hold expired {released_at - killed:.2f} s after the kill; "
           f"the next episode ran and released its hold {done_at - killed:.1f} s after it")


def test_a_camera_that_stops_mid_episode_aborts_by_wall_clock_with_the_fallback(mission, capsys):
    m = mission(camera={"stop_after_frames": 12}, optimize={"fallback": {"led_power": 1.0, "exposure_us": 5000}})
    applied = []
    m.session.declare_subscriber(f"nighthawk/{m.robot}/telemetry/setpoint",
                                 lambda s: applied.append(s.payload.to_string()))
    m.start()
    held_at, held = m.wait_state(holding, 60, "NightHawk's hold")
    released_at, state = m.wait_state(lambda s: s["released_id"] == held["hold_id"], 10, "the release")
    assert state["released"] == "resume", "released by the graph, not left to expire"
    wait_until(lambda: "applying the fallback setting" in m.graph_log(), 5, "the fallback")
    assert "no score for" in m.graph_log()
    wait_until(lambda: any('"led_power":1.0' in a and '"exposure_us":5000.0' in a for a in applied), 5,
               "the fallback setting applied")
    report(capsys, "the camera stops mid-episode", f"aborted and released {released_at - held_at:.2f} s after "
           "the hold (no_frames_ms 1000), fallback LED 1.0 / 5 ms applied")


def test_a_refused_hold_never_gets_paused_mode_setpoints(tmp_path, capsys):
    """A sidecar that answers every hold ok:false (the robot refused): the episode aborts, no
    candidate setting is applied, and the robot is never paused."""
    m = Mission(tmp_path, sidecar=False)
    import json

    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{m.sidecar_port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    refuser = zenoh.open(conf)
    requests = []

    def refuse(sample):
        request = json.loads(sample.payload.to_string())
        requests.append(request)
        refuser.put(f"spot/{m.robot}/ack", json.dumps({
            "seq": request["seq"], "action": request["action"], "ok": False, "detail": "robot refused",
            "backend": "fake", "hold_id": request["hold_id"], "outcome": "failed"}))

    subscriber = refuser.declare_subscriber(f"spot/{m.robot}/cmd", refuse)
    try:
        m.start()
        wait_until(lambda: "the robot side refused the hold" in m.graph_log(), 60, "the abort")
        time.sleep(1.0)
    finally:
        m.stop()
        subscriber.undeclare()
        refuser.close()
    rows = read_trace(m.trace)
    assert rows and not any(r["paused"] == "true" for r in rows)
    settings = {(float(r["led_power"]), float(r["exposure_us"])) for r in rows}
    # The camera's own start (LED off) until the first setpoint, then the initial setting only.
    assert settings <= {(0.0, 2000.0), (0.3, 2000.0)}, f"a candidate was applied: {sorted(settings)[:5]}"
    assert any(r["action"] == "pause" for r in requests)
    report(capsys, "an ok:false ack", f"{len(rows)} frames, none paused, no candidate applied")


def test_a_human_lease_makes_the_hold_unavailable_and_the_episode_walks(mission, capsys):
    m = mission()
    m.put_operator({"lease": "human"})
    m.wait_state(lambda s: s["hold"] == "operator", 10, "the operator's hold")
    m.start()
    wait_until(lambda: "evaluating on walking frames" in m.graph_log(), 60, "a walking episode")
    wait_until(lambda: "optimisation episode done" in m.graph_log(), 60, "the episode's end")
    m.stop()
    rows = read_trace(m.trace)
    assert not any(r["paused"] == "true" for r in rows), "the robot was never stopped"
    assert "unavailable" in m.sidecar.text()
    assert all(s["hold"] != "nighthawk" for _, s in m.history)
    report(capsys, "a human holds the lease", "hold answered unavailable, the episode ran walking, "
           f"{len(rows)} frames, none paused")


def test_an_operator_pause_during_the_hold_is_never_released(mission, capsys):
    m = mission(optimize={"budget_s": 8}).start()
    _, held = m.wait_state(holding, 60, "NightHawk's hold")
    m.put_operator({"paused": True})
    paused_at = time.monotonic()
    taken_at, state = m.wait_state(lambda s: s["hold"] == "operator", 5, "the operator's hold")
    assert (state["released"], state["released_id"]) == ("operator", held["hold_id"])
    wait_until(lambda: "the operator took the robot over" in m.graph_log(), 10, "the episode's abort")
    time.sleep(1.5)
    m.stop_graph()
    rows = read_trace(m.trace)
    assert rows[-1]["paused"] == "true", "the robot stays as the operator left it"
    after = m.sidecar.text().split("intervened")[-1]
    assert "sent resume" not in after and "resuming" not in after, "NightHawk never walked it on"
    assert all(s["hold"] == "operator" for _, s in m.history if _ > taken_at)
    report(capsys, "the operator pauses during NightHawk's hold",
           f"hold handed to the operator {taken_at - paused_at:.2f} s after; never resumed")


@pytest.mark.parametrize("where", [["--listen", "tcp/0.0.0.0:7447"], ["--connect", "tcp/192.0.2.7:7447"]])
def test_the_sidecar_refuses_a_plain_endpoint_off_loopback(where, capsys):
    done = subprocess.run([str(SIDECAR), "--backend", "sim", *where], capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert "refusing to serve robot commands" in done.stderr
    assert "--zenoh-config" in done.stderr and "--insecure" in done.stderr
    report(capsys, "the sidecar on a plain non-loopback endpoint", f"refused ({' '.join(where)})")


def test_duplicated_reordered_and_replayed_requests_never_hold_after_the_release(tmp_path, capsys):
    """Straight to the sidecar process over Zenoh, as a faulty or hostile link would deliver them."""
    import json
    import queue

    from robot import Sidecar, free_port, peer

    robot, port = "fault-replay", free_port()
    sidecar = Sidecar(tmp_path, robot, ["--listen", f"tcp/127.0.0.1:{port}"])
    session = peer([f"tcp/127.0.0.1:{port}"])
    acks, sims = queue.Queue(), []
    subscribers = [
        session.declare_subscriber(f"spot/{robot}/ack", lambda s: acks.put(json.loads(s.payload.to_string()))),
        session.declare_subscriber(f"spot/{robot}/sim", lambda s: sims.append(json.loads(s.payload.to_string()))),
    ]
    try:
        wait_until(lambda: session.declare_publisher(f"spot/{robot}/cmd").matching_status.matching, 10, "the sidecar")
        time.sleep(0.5)

        def send(seq, action, hold="h-1"):
            session.put(f"spot/{robot}/cmd", json.dumps(
                {"seq": seq, "action": action, "hold_id": hold, "expires_in_s": 30}))
            while (ack := acks.get(timeout=10))["seq"] != seq or ack["hold_id"] != hold:
                pass
            return ack["outcome"]

        outcomes = [send(*m) for m in [(1, "pause"), (1, "pause"), (2, "resume"), (2, "resume"),
                                        (1, "pause"), (3, "pause"), (4, "renew"),
                                        (2, "resume", "h-2"), (1, "pause", "h-2")]]
        time.sleep(1.0)  # the sim backend restates its last command twice a second
    finally:
        for s in subscribers:
            s.undeclare()
        session.close()
        sidecar.stop()
    assert outcomes == ["held", "stale", "released", "stale", "stale", "stale", "stale", "stale", "stale"]
    actions = [c["action"] for c in {c["seq"]: c for c in sims}.values()]
    assert actions == ["pause", "resume"], "one pause, one release, nothing after it"
    assert "already ended (resume): ignored" in sidecar.text()
    report(capsys, "duplicated, reordered and replayed hold messages", "9 requests: 1 hold, 1 release, 7 ignored")


def test_a_link_cut_during_a_hold_expires_on_the_robot_and_alarms_the_graph(tmp_path, capsys):
    """The sidecar reaches the graph through a relay that the test cuts during NightHawk's hold."""
    from robot import Proxy, Sidecar, free_port

    m = Mission(tmp_path, sidecar=False, graph_connect=[], optimize={"budget_s": 3, "hold_margin_s": 1})
    proxy = Proxy(free_port(), m.graph_port)
    m.start()
    sidecar = Sidecar(tmp_path, m.robot, ["--connect", f"tcp/127.0.0.1:{proxy.port}"])
    try:
        wait_until(lambda: "the robot stands still" in m.graph_log(), 60, "NightHawk's hold")
        proxy.cut()
        cut_at = time.monotonic()
        wait_until(lambda: "ALARM: no state from the Spot sidecar" in m.graph_log(), 10, "the graph's alarm")
        alarm_s = time.monotonic() - cut_at
        wait_until(lambda: "expired unrenewed" in sidecar.text(), 15, "the sidecar's expiry")
        expired_s = time.monotonic() - cut_at
        proxy.restore()
        wait_until(lambda: "link back, reconciled" in m.graph_log(), 30, "the reconciliation")
        reconciled_s = time.monotonic() - cut_at
        time.sleep(1.5)  # the sim backend restates the release the cut swallowed
        m.stop_graph()
    finally:
        m.stop()
        sidecar.stop()
        proxy.cut()
    # The simulated robot's pause and resume come from the sidecar through the cut link, so a walking
    # frame after the hold's frames means the release arrived once the link was back. The trigger may
    # open a second episode afterwards; the graph's stop then releases that hold too.
    paused = [r["paused"] == "true" for r in read_trace(m.trace)]
    held_from = paused.index(True)
    walking_again = next((i for i in range(held_from, len(paused)) if not paused[i]), None)
    assert walking_again is not None, "walking again once the link is back"
    # The sidecar's hold events in order: its last hold ended, by expiry or by the graph's release.
    holds = re.findall(r"pause: held|resume: released|expired unrenewed: released", sidecar.text())
    assert holds and holds[-1] != "pause: held", f"the robot is left walking when the graph stops: {holds}"
    report(capsys, "the Zenoh link cut during a hold", f"graph alarm after {alarm_s:.2f} s, robot-side expiry "
           f"after {expired_s:.2f} s, reconciled {reconciled_s:.1f} s after the cut")
