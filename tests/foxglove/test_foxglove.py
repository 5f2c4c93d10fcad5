"""record/mcap and report/foxglove against independent readers: Python `mcap` for the file and a plain
`websockets` client speaking `foxglove.sdk.v1` for the live server.

What must hold: the file has the channels and schema names, one image and one header per frame the
simulator rendered, one message per message published, and log times that never go backwards; a
replay of it through the scorer gives the live run's scores, and so do `nighthawk score` and
`nighthawk experiment recording` on it; a
recording killed with SIGKILL mid-mission still gives up its complete chunks; a websocket client
subscribed to a running graph receives images and scores."""

import asyncio
import csv
import json
import os
import re
import signal
import socket
import struct
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
import websockets
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Chunk, Message, Schema

ROOT = Path(__file__).resolve().parents[2]
NIGHTHAWK = ROOT / "target" / "debug" / "nighthawk"
JSON_TOPICS = {"/camera/header": "nighthawk.FrameHeader", "/nighthawk/score": "nighthawk.Score",
               "/nighthawk/status": "nighthawk.OptimizerStatus", "/nighthawk/optimum": "nighthawk.OptimizerStatus",
               "/nighthawk/setpoint": "nighthawk.Setpoint", "/nighthawk/trigger": "nighthawk.TriggerEvent",
               "/nighthawk/robot": "nighthawk.RobotCommand", "/nighthawk/motion": "nighthawk.Motion"}

CAMERA = ("mode: lockstep, width: 160, height: 120, fps: 30, seed: 3, pipe_length_m: {length}, start_before_m: 0.2, "
          "end_after_m: 0.2, exposure_us: 2000")


def sink(node: str, params: str) -> list:
    """Edits that keep dataflow.yaml's `record` or `live` node with these params, on the camera's frames, or drop it."""
    if not params:
        return ["--set", f"!{node}"]
    return ["--set", f"{node}.params={{ {params} }}", "--set", f"{node}.inputs.frames={{ source: camera/frames, queue: lossless }}"]


def mission(work: Path, length: float, record: str = "", live: str = "") -> Path:
    """dataflow.yaml on a short pipe at 160x120, its frames traced and its scores logged, with the sinks asked for."""
    graph = work / "mission.yaml"
    edits = [f"name=foxglove-{os.getpid()}",
             f"camera.params={{ {CAMERA.format(length=length)}, trace: \"{work / 'frames.csv'}\" }}",
             "!small", "!bridge",
             "score.inputs.frames={ source: camera/frames, queue: lossless }",
             "trigger.params={ epsilon_rel: 0.15 }",
             "optimize.params={ max_evaluations: 8, n_initial: 4, fps: 30, exposure_us: [100, 30000] }",
             "-optimize.inputs.motion",
             f"console.params={{ refresh_ms: 0, scores_csv: \"{work / 'scores.csv'}\" }}"]
    args = [str(NIGHTHAWK), "graph", str(ROOT / "dataflow.yaml"), "--out", str(graph)]
    for edit in edits:
        args += ["--set", edit]
    args += sink("record", record) + sink("live", live)
    made = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr[-3000:]
    return graph


def run(graph: Path, timeout: float = 300) -> str:
    if not NIGHTHAWK.is_file():
        pytest.fail(f"{NIGHTHAWK} is missing: build it with `cargo build` (tools/test-all does)")
    done = subprocess.run([str(NIGHTHAWK), "run", str(graph)], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "NO_COLOR": "1"})
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stderr


def rows(path: Path):
    with open(path) as f:
        return list(csv.DictReader(f))


def assert_rescores_to(recording: Path, scores):
    """`nighthawk score` on the recording gives every live score, with the frame's setting."""
    scored = subprocess.run([str(NIGHTHAWK), "score", str(recording), "--metric", "r2d2", "--model", "faster2d2",
                             "--json"], capture_output=True, text=True, timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    offline = [json.loads(line) for line in scored.stdout.splitlines()]
    assert len(offline) == len(scores)
    for live, row in zip(scores, offline):
        assert row["guarded"] == pytest.approx(float(live["value"]), rel=1e-9, abs=1e-9)
        assert row["exposure_us"] == pytest.approx(float(live["exposure_us"]), rel=1e-6)
        assert row["led_power"] == pytest.approx(float(live["led_power"]), abs=1e-6)


def test_a_recording_reads_back_replays_and_rescores_to_the_live_scores(tmp_path):
    recording = tmp_path / "mission.mcap"
    log = run(mission(tmp_path, 1.0, record=f"path: {recording}, chunk_bytes: 65536"))
    frames, scores = rows(tmp_path / "frames.csv"), rows(tmp_path / "scores.csv")
    assert len(frames) > 60 and len(scores) == len(frames)

    with open(recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == {"/camera/image": "foxglove.RawImage", **JSON_TOPICS}
        counts, previous, backwards, header_times = Counter(), 0, 0, []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            backwards += message.log_time < previous
            previous = message.log_time
            if channel.topic == "/camera/header":
                header = json.loads(message.data)
                header_times.append(header["capture_time_ns"])
                assert message.log_time == header["capture_time_ns"], "frames are logged at their capture time"
    assert backwards == 0, "log times went backwards"
    assert counts["/camera/image"] == counts["/camera/header"] == len(frames)
    assert counts["/nighthawk/score"] == counts["/nighthawk/motion"] == counts["/nighthawk/setpoint"] == len(frames)
    # The recorder's own count of messages is what the file holds.
    published = int(re.search(r"recording finished frames=\d+ messages=(\d+)", log).group(1))
    assert sum(counts[t] for t in JSON_TOPICS if t != "/camera/header") == published
    assert counts["/nighthawk/optimum"] >= 1 and counts["/nighthawk/robot"] >= 2
    assert summary.statistics.chunk_count > 3, "small chunks, many of them"

    # The shipped layout names only topics and fields the recording has.
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    with open(recording, "rb") as f:
        first = {}
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "json":
                first.setdefault(channel.topic, json.loads(message.data))
    for panel, config in layout["configById"].items():
        paths = [p["value"] for p in config.get("paths", [])]
        paths += [config[k] for k in ("topicPath",) if k in config]
        paths += [config["imageMode"]["imageTopic"]] if "imageMode" in config else []
        for path in paths:
            topic, _, field = path.partition(".")
            assert topic in schemas, f"{panel}: {topic} is not recorded"
            if field:
                assert field in first[topic], f"{panel}: {topic} has no field {field}"

    # Replayed in lockstep through the same scorer: the same scores, frame for frame.
    replay = tmp_path / "replay.yaml"
    replay.write_text(f"""name: replay-{os.getpid()}
nodes:
  - id: camera
    operator: capture/replay
    params: {{ path: {recording} }}
    inputs: {{ advance: score/scores }}
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: {{ model: faster2d2, objective: guarded, threads: 1 }}
    inputs: {{ frames: camera/frames }}
    outputs: [scores]
  - id: console
    operator: report/console
    params: {{ refresh_ms: 0, scores_csv: {tmp_path / 'replayed.csv'} }}
    inputs: {{ scores: score/scores }}
""")
    run(replay)
    replayed = rows(tmp_path / "replayed.csv")
    assert len(replayed) == len(scores)
    for live, again in zip(scores, replayed):
        assert float(again["value"]) == pytest.approx(float(live["value"]), rel=1e-9, abs=1e-9)
        assert float(again["exposure_us"]) == pytest.approx(float(live["exposure_us"]), rel=1e-6)
        assert float(again["led_power"]) == pytest.approx(float(live["led_power"]), abs=1e-6)

    # And `nighthawk score` re-scores the recording offline.
    assert_rescores_to(recording, scores)

    # `nighthawk experiment recording` re-scores it with every objective into a report.
    study = tmp_path / "rescored"
    done = subprocess.run([str(NIGHTHAWK), "experiment", "recording", "--recording", str(recording), "--out",
                           str(study)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    table = rows(study / "scores.csv")
    assert len(table) == len(scores)
    for live, row in zip(scores, table):
        assert float(row["guarded"]) == pytest.approx(float(live["value"]), rel=1e-9, abs=1e-9)
    report = (study / "report.md").read_text()
    assert "Spearman" in report and "| guarded |" in report


def test_a_png_recording_replays_to_the_live_scores(tmp_path):
    recording = tmp_path / "png.mcap"
    run(mission(tmp_path, 1.0, record=f"path: {recording}, image: png"))
    scores = rows(tmp_path / "scores.csv")
    with open(recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        images = [c for c in summary.channels.values() if c.topic == "/camera/image"]
        assert [summary.schemas[c.schema_id].name for c in images] == ["foxglove.CompressedImage"]
        formats = Counter()
        for schema, channel, message in reader.iter_messages(topics=["/camera/image"]):
            # foxglove.CompressedImage: field 4 is `format`; PNG data starts with its signature.
            assert b"\x89PNG\r\n\x1a\n" in message.data
            formats["png" if b"png" in message.data else "other"] += 1
    assert formats == {"png": len(scores)}
    # PNG is lossless: re-scoring the recording gives the live scores exactly.
    assert_rescores_to(recording, scores)


def test_a_recording_killed_mid_mission_gives_up_its_complete_chunks(tmp_path):
    recording = tmp_path / "killed.mcap"
    graph = mission(tmp_path, 30.0, record=f"path: {recording}, chunk_bytes: 32768, flush_ms: 200")
    process = subprocess.Popen([str(NIGHTHAWK), "run", str(graph)], stdout=subprocess.DEVNULL,
                               stderr=open(tmp_path / "graph.log", "w"), start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (recording.exists() and recording.stat().st_size > 400_000):
            assert process.poll() is None, (tmp_path / "graph.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the recording never grew"
            time.sleep(0.2)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=20)

    messages, chunks, error = Counter(), 0, None
    with open(recording, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Message):
                    messages[record.channel_id] += 1
        except (McapError, EOFError, struct.error, ValueError) as e:
            error = e
    with open(recording, "rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                chunks += isinstance(record, Chunk)
        except (McapError, EOFError, struct.error, ValueError):
            pass
    assert error is not None, "a killed writer leaves no footer"
    assert chunks >= 5 and sum(messages.values()) > 100, (chunks, messages)
    # The replay reads it too, up to the last complete chunk.
    scored = subprocess.run([str(NIGHTHAWK), "score", str(recording), "--metric", "mean-intensity", "--json"],
                            capture_output=True, text=True, timeout=300)
    assert scored.returncode == 0, scored.stderr[-2000:]
    assert "complete chunks" in scored.stderr
    assert len(scored.stdout.splitlines()) >= 10


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


async def subscribe(port: int, topics, want: int, timeout_s: float):
    """A foxglove.sdk.v1 client: subscribes to `topics` once advertised; counts binary messageData per topic."""
    received = Counter()
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket_ = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                                               max_size=None)
            break
        except OSError:
            assert time.monotonic() < deadline, "the server never listened"
            await asyncio.sleep(0.5)
    async with socket_:
        assert socket_.subprotocol == "foxglove.sdk.v1"
        by_id, next_sub = {}, 1
        while min(received[t] for t in topics) < want:
            assert time.monotonic() < deadline, f"received {dict(received)}"
            try:
                message = await asyncio.wait_for(socket_.recv(), timeout=max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                continue
            if isinstance(message, str):
                op = json.loads(message)
                if op.get("op") == "advertise":
                    subs = []
                    for channel in op["channels"]:
                        if channel["topic"] in topics:
                            by_id[next_sub] = (channel["topic"], channel["schemaName"])
                            subs.append({"id": next_sub, "channelId": channel["id"]})
                            next_sub += 1
                    if subs:
                        await socket_.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif message[0] == 1:  # messageData: opcode, subscription id, log time, payload
                subscription = struct.unpack_from("<I", message, 1)[0]
                topic, schema = by_id[subscription]
                received[topic] += 1
                if topic == "/nighthawk/score":
                    score = json.loads(message[13:])
                    assert isinstance(score["value"], float) and score["frame_seq"] >= 0
    return received, {t: s for t, s in by_id.values()}


def test_the_live_server_serves_images_and_scores_to_a_websocket_client(tmp_path):
    port = free_port()
    graph = mission(tmp_path, 30.0, live=f"port: {port}, message_backlog_size: 16")
    process = subprocess.Popen([str(NIGHTHAWK), "run", str(graph)], stdout=subprocess.DEVNULL,
                               stderr=open(tmp_path / "graph.log", "w"), start_new_session=True)
    try:
        received, schemas = asyncio.run(subscribe(port, ["/camera/image", "/nighthawk/score"], 5, 90))
        assert process.poll() is None, "the graph stopped"
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=30)
    assert schemas == {"/camera/image": "foxglove.RawImage", "/nighthawk/score": "nighthawk.Score"}
    assert received["/camera/image"] >= 5 and received["/nighthawk/score"] >= 5


def test_a_capped_recording_rotates_into_files_that_each_read_whole(tmp_path):
    recording = tmp_path / "capped.mcap"
    run(mission(tmp_path, 1.0, record=f"path: {recording}, chunk_bytes: 65536, max_file_bytes: 300000"))
    frames = rows(tmp_path / "frames.csv")
    files = [recording] + sorted(tmp_path.glob("capped-*.mcap"), key=lambda p: int(p.stem.split("-")[1]))
    assert len(files) >= 3, files
    images = 0
    for path in files:
        assert path.stat().st_size < 300000 + 2 * 65536, f"{path} overran its cap by more than a chunk"
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()  # each file is finished: it has its summary
        images += sum(n for cid, n in summary.statistics.channel_message_counts.items()
                      if summary.channels[cid].topic == "/camera/image")
    assert images == len(frames), "rotation loses no frame"

    stopped = tmp_path / "stopped.mcap"
    (tmp_path / "frames.csv").unlink()
    log = run(mission(tmp_path, 1.0, record=f"path: {stopped}, chunk_bytes: 65536, max_file_bytes: 300000, "
                                            f"rotate: false"))
    assert not list(tmp_path.glob("stopped-*.mcap")) and "stopped (rotate: false)" in log
