"""examples/culvert-ros2.yaml seen as a ROS 2 (Jazzy, rmw_zenoh) node would see it, by independent
readers: Python eclipse-zenoh for the session, tests/ros2/ros2_wire.py for rmw_zenoh's grammar, and
rosbags for CDR and the RIHS01 type hashes.

What must hold: liveliness tokens for the node, its publishers and its service, each by rmw_zenoh's
grammar and with rosbags' hash of its type; Image samples whose attachment carries increasing
sequence numbers and the publisher's GID, and whose pixels are the simulator's frame; camera info
and diagnostics that decode; the Trigger service starting an episode; under mutual TLS the viewer
sees the topics and its service call is refused, the operator's is answered."""

import json
import os
import queue
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from PIL import Image as PngImage

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "security"))
import ros2_wire as wire  # noqa: E402
from secure_graph import (SECURE_EXAMPLE, edited_graph, free_port, running_graph, security_init,  # noqa: E402
                          wait_for_graph)

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "culvert-ros2.yaml"
NAMESPACE = "/nighthawk"
IMAGE, INFO, DIAGNOSTICS = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "diagnostic_msgs/msg/DiagnosticArray"
TRIGGER = "std_srvs/srv/Trigger"
FPS = 30  # the example's camera


def client(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def tokens(session: zenoh.Session, timeout: float = 30.0) -> dict:
    """Every NightHawk liveliness token by kind and name, once the service's has appeared."""
    deadline = time.monotonic() + timeout
    while True:
        found = {}
        for reply in session.liveliness().get("@ros2_lv/0/**", timeout=2.0):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            parsed = wire.parse_liveliness(key)
            found[(parsed["kind"], parsed.get("topic") or parsed["fully_qualified_node_name"])] = (key, parsed)
        if ("SS", f"{NAMESPACE}/optimize") in found or time.monotonic() > deadline:
            return found
        time.sleep(0.5)


def collect(session: zenoh.Session, key: str, count: int, timeout: float = 60.0) -> list:
    got: queue.Queue = queue.Queue()
    subscriber = session.declare_subscriber(
        key, lambda s: got.put((s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment else None)))
    samples, deadline = [], time.monotonic() + timeout
    while len(samples) < count and time.monotonic() < deadline:
        try:
            samples.append(got.get(timeout=1.0))
        except queue.Empty:
            pass
    subscriber.undeclare()
    return samples


def call_trigger(session: zenoh.Session, key: str, seq: int, gid: bytes) -> list:
    return list(session.get(key, payload=wire.encode_trigger_request(),
                            attachment=wire.pack_attachment(seq, time.time_ns(), gid),
                            target=zenoh.QueryTarget.ALL_COMPLETE, timeout=5.0))


def key_of(ros_type: str, topic: str) -> str:
    return wire.data_key(0, topic, wire.dds_type_name(ros_type), wire.rihs01(ros_type))


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    work = tmp_path_factory.mktemp("ros2")
    port = free_port()
    graph = edited_graph(EXAMPLE, work / "ros2.yaml", [
        f"name=ros2-{os.getpid()}",
        f"camera.params.trace={work / 'frames.csv'}",
        f"camera.params.record_frames={work / 'frames'}",
        "camera.params.pipe_length_m=30",
        f"bridge.params.zenoh.listen=[\"tcp/127.0.0.1:{port}\"]",
        "!record", "!live",
    ])
    with running_graph(work, graph) as (process, log):
        session = wait_for_graph(lambda: client(port), process, log)
        yield work, session, log
        session.close()


def test_discovery_tokens_follow_rmw_zenoh_s_grammar_with_rosbags_hashes(mission):
    _, session, _ = mission
    found = tokens(session)
    node = [parsed for (kind, _), (_, parsed) in found.items() if kind == "NN"]
    assert len(node) == 1 and node[0]["namespace"] == NAMESPACE and node[0]["node_name"] == "nighthawk", found
    for kind, name, ros_type in [("MP", f"{NAMESPACE}/camera/image_raw", IMAGE),
                                 ("MP", f"{NAMESPACE}/camera/camera_info", INFO),
                                 ("MP", f"{NAMESPACE}/diagnostics", DIAGNOSTICS),
                                 ("SS", f"{NAMESPACE}/optimize", TRIGGER)]:
        assert (kind, name) in found, f"no {kind} token for {name}: {sorted(found)}"
        _, parsed = found[(kind, name)]
        assert parsed["type_hash"] == wire.rihs01(ros_type), (name, parsed["type_hash"])
        assert parsed["type"] == wire.dds_type_name(ros_type) and parsed["qos_canonical"], parsed
    images = found[("MP", f"{NAMESPACE}/camera/image_raw")][1]["qos"]
    assert images["reliability_name"] == "BEST_EFFORT" and images["depth"] == 1, images
    state = found[("MP", f"{NAMESPACE}/diagnostics")][1]["qos"]
    assert state["reliability_name"] == "RELIABLE", state


def test_images_carry_rmw_zenoh_s_attachment_and_the_simulator_s_pixels(mission):
    work, session, _ = mission
    token = tokens(session)[("MP", f"{NAMESPACE}/camera/image_raw")][0]
    samples = collect(session, key_of(IMAGE, f"{NAMESPACE}/camera/image_raw"), 5)
    assert len(samples) == 5, "fewer than 5 images in a minute"
    seqs = []
    for payload, attachment in samples:
        assert attachment is not None, "a sample without the attachment is dropped by rmw_zenoh"
        seq, ts_ns, gid = wire.unpack_attachment(attachment)
        assert gid == wire.entity_gid(token)
        assert abs(ts_ns - time.time_ns()) < 120e9
        seqs.append(seq)
        image = wire.decode(IMAGE, payload)
        assert (image.width, image.height, image.encoding, image.step) == (640, 480, "mono8", 640)
        assert image.header.frame_id == "camera"
        # The frame with this capture time (the simulator's clock: frame n at n / fps), as the
        # simulator saved it before sending it.
        frame = round((image.header.stamp.sec + image.header.stamp.nanosec * 1e-9) * FPS)
        png = np.asarray(PngImage.open(work / "frames" / f"{frame:06}.png"))
        assert np.array_equal(np.frombuffer(image.data, np.uint8).reshape(480, 640), png), frame
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), seqs


def test_camera_info_and_diagnostics_decode(mission):
    _, session, _ = mission
    (info_payload, _), = collect(session, key_of(INFO, f"{NAMESPACE}/camera/camera_info"), 1)
    info = wire.decode(INFO, info_payload)
    fx = 320 / np.tan(np.radians(63.7) / 2)
    assert (info.width, info.height) == (640, 480)
    assert info.k[0] == pytest.approx(fx) and info.k[4] == pytest.approx(fx) and info.k[8] == 1.0
    (diag_payload, _), = collect(session, key_of(DIAGNOSTICS, f"{NAMESPACE}/diagnostics"), 1)
    diagnostics = wire.decode(DIAGNOSTICS, diag_payload)
    names = [s.name for s in diagnostics.status]
    assert names == ["nighthawk: score", "nighthawk: applied setting", "nighthawk: optimizer"], names
    score = {kv.key: kv.value for kv in diagnostics.status[0].values}
    assert float(score["value"]) >= 0 and float(score["exposure_us"]) > 0, score


def test_the_trigger_service_starts_an_episode(mission):
    _, session, _ = mission
    tokens(session)
    key = key_of(TRIGGER, f"{NAMESPACE}/optimize")
    states: queue.Queue = queue.Queue()
    commands: queue.Queue = queue.Queue()
    subscribers = [
        session.declare_subscriber("nighthawk/spot/telemetry/state",
                                   lambda s: states.put(json.loads(s.payload.to_string()))),
        session.declare_subscriber("nighthawk/spot/telemetry/command",
                                   lambda s: commands.put(json.loads(s.payload.to_string()))),
    ]

    def next_state(deadline: float) -> dict:
        assert time.monotonic() < deadline, "no telemetry/state in time"
        return states.get(timeout=max(0.1, deadline - time.monotonic()))

    # Between episodes, so that the call starts one rather than queueing behind one.
    deadline = time.monotonic() + 90
    state = next_state(deadline)
    while str(state["state"]).lower() != "normal" or state["episode"] < 1:
        state = next_state(deadline)
    before = state["episode"]
    gid = bytes(range(16))
    replies = call_trigger(session, key, 7, gid)
    assert len(replies) == 1 and replies[0].ok is not None, replies
    response = wire.decode(TRIGGER + "_Response", replies[0].ok.payload.to_bytes())
    assert response.success, response.message
    assert "ROS 2 service /nighthawk/optimize" in response.message
    seq, _, reply_gid = wire.unpack_attachment(replies[0].ok.attachment.to_bytes())
    assert (seq, reply_gid) == (7, gid), "the reply must name the request it answers"
    command = commands.get(timeout=5.0)
    assert command["ok"] and command["command"] == "/nighthawk/optimize", command
    deadline = time.monotonic() + 30
    state = next_state(deadline)
    while not (str(state["state"]).lower() == "optimizing" and state["episode"] > before):
        state = next_state(deadline)
    for subscriber in subscribers:
        subscriber.undeclare()


def test_under_mutual_tls_the_viewer_sees_the_topics_and_only_the_operator_may_call(tmp_path):
    port = free_port()
    security_init(tmp_path, port)
    graph = edited_graph(SECURE_EXAMPLE, tmp_path / "ros2-secure.yaml", [
        "bridge.params.ros2.enabled=true", "bridge.inputs.frames=camera/frames"], cwd=tmp_path)

    def open_as(role: str) -> zenoh.Session:
        os.chdir(tmp_path)
        return zenoh.open(zenoh.Config.from_file(str(tmp_path / "security" / f"{role}.json5")))

    with running_graph(tmp_path, graph) as (process, log):
        viewer = wait_for_graph(lambda: open_as("viewer"), process, log)
        operator = open_as("operator")
        key = key_of(TRIGGER, f"{NAMESPACE}/optimize")
        assert ("SS", f"{NAMESPACE}/optimize") in tokens(viewer), "the viewer discovers the service"
        assert collect(viewer, key_of(IMAGE, f"{NAMESPACE}/camera/image_raw"), 1), "the viewer sees images"
        refused = call_trigger(viewer, key, 1, bytes(16))
        assert not [r for r in refused if r.ok is not None], "the viewer's service call was answered"
        answered = call_trigger(operator, key, 2, bytes(16))
        assert answered and answered[0].ok is not None, "the operator's service call was not answered"
        assert wire.decode(TRIGGER + "_Response", answered[0].ok.payload.to_bytes()).success
        viewer.close()
        operator.close()


def test_a_ros2_profile_recording_reads_with_mcap_ros2_and_rosbags(tmp_path):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    recording = tmp_path / "mission.mcap"
    graph = edited_graph(ROOT / "dataflow.yaml", tmp_path / "record.yaml", [
        f"name=ros2-record-{os.getpid()}",
        "camera.params={ mode: lockstep, width: 160, height: 120, fps: 30, seed: 3, pipe_length_m: 1, "
        f"start_before_m: 0.2, end_after_m: 0.2, exposure_us: 2000, trace: \"{tmp_path / 'frames.csv'}\" }}",
        "!small", "!bridge", "!live",
        "score.inputs.frames={ source: camera/frames, queue: lossless }",
        "trigger.params={ epsilon_rel: 0.15 }",
        "optimize.params={ max_evaluations: 6, n_initial: 3, fps: 30, exposure_us: [100, 30000] }",
        "-optimize.inputs.motion",
        f"record.params={{ path: \"{recording}\", profile: ros2 }}",
        "record.inputs.frames={ source: camera/frames, queue: lossless }",
    ])
    import subprocess
    done = subprocess.run([str(ROOT / "target" / "debug" / "nighthawk"), "run", str(graph)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    frames = len((tmp_path / "frames.csv").read_text().splitlines()) - 1
    by_topic: dict = {}
    for message in read_ros2_messages(str(recording)):
        by_topic.setdefault(message.channel.topic, []).append(message)
    images = by_topic["/nighthawk/camera/image_raw"]
    assert len(images) == frames and frames > 10, (len(images), frames)
    first = images[0].ros_msg
    assert (first.width, first.height, first.encoding, len(first.data)) == (160, 120, "mono8", 160 * 120)
    assert images[0].schema.name == IMAGE and images[0].schema.encoding == "ros2msg"
    diagnostics = by_topic["/nighthawk/diagnostics"]
    assert len(diagnostics) == frames
    assert diagnostics[-1].ros_msg.status[2].name == "nighthawk: optimizer"
    with AnyReader([recording]) as reader:
        connections = {c.topic: c for c in reader.connections}
        assert connections["/nighthawk/camera/image_raw"].msgtype == IMAGE
        decoded = [reader.deserialize(raw, c.msgtype)
                   for c, _, raw in reader.messages(connections=[connections["/nighthawk/camera/image_raw"]])]
    assert len(decoded) == frames
    assert bytes(decoded[0].data) == bytes(first.data)
