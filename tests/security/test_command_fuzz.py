"""Hostile commands from an authorised client: examples/culvert-secure.yaml with the operator's
certificate, its per-key rate limit raised so every payload is parsed, takes 10 000 random and
mutated command payloads as queries. Each must get exactly one reply, ok where the payload is a
valid command and an error where it is not; then a flood of puts must be rate-limited and the
drops published. Afterwards the graph answers, nothing panicked, and its memory is flat."""

import json
import random
import time
from pathlib import Path

import pytest
import zenoh

from secure_graph import SECURE_EXAMPLE, edited_graph, free_port, running_graph, security_init, wait_for_graph

MAX_COUNT = 1000  # ParamUpdate::MAX_COUNT
PAYLOADS = 10_000
RATE_HZ, BURST = 1000, 1000
# Queries in flight at once, and batches paced to half RATE_HZ, so the rate limit drops none.
BATCH = 20
BATCH_S = 2 * BATCH / RATE_HZ


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.fixture(scope="module")
def operator(tmp_path_factory):
    work = tmp_path_factory.mktemp("fuzz")
    security_init(work, free_port())
    graph = edited_graph(SECURE_EXAMPLE, work / "graph.yaml", [
        f"bridge.params.command_rate_hz={RATE_HZ}", f"bridge.params.command_burst={BURST}"], cwd=work)
    with running_graph(work, graph) as (process, log):
        session = wait_for_graph(lambda: zenoh.open(zenoh.Config.from_file("security/operator.json5")), process, log)
        yield session, process, log
        session.close()


def valid_params(rng: random.Random) -> dict:
    fields = {
        "epsilon": lambda: rng.uniform(0, 1e6),
        "epsilon_rel": lambda: rng.uniform(0, 1),
        "consecutive": lambda: rng.randint(1, MAX_COUNT),
        "max_evaluations": lambda: rng.randint(1, MAX_COUNT),
    }
    chosen = rng.sample(sorted(fields), rng.randint(1, len(fields)))
    return {name: fields[name]() for name in chosen}


def invalid_params(rng: random.Random) -> bytes:
    cases = [
        lambda: {"epsilon_rel": rng.choice([1.5, -0.1, 7e9])},
        lambda: {"epsilon": -rng.uniform(1e-9, 1e9)},
        lambda: {"consecutive": rng.choice([0, MAX_COUNT + 1, -1, 1.5, 1e30, 2**64])},
        lambda: {"max_evaluations": rng.choice([0, MAX_COUNT + 1, "15", None, [15]])},
        lambda: {"epsilon_rel": rng.choice(["0.2", True, {}, [0.2]])},
        lambda: {"unknown": 1},
        lambda: {**valid_params(rng), "extra": rng.random()},
        lambda: {},
        lambda: rng.choice([[], [1, 2], "text", 3, None, True]),
        lambda: {"epsilon_rel": "x" * 1_000_000},
    ]
    raw = [
        b'{"epsilon": NaN}', b'{"epsilon_rel": Infinity}', b'{"epsilon": -Infinity}',
        b"[" * 100_000 + b"]" * 100_000, b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
        b"\xff\xfe\x00garbage", b'{"epsilon_rel": 0.2', b'{"epsilon_rel": 0.2}}',
    ]
    if rng.random() < 0.2:
        return rng.choice(raw)
    return json.dumps(rng.choice(cases)()).encode()


def invalid_optimize(rng: random.Random) -> bytes:
    return json.dumps(rng.choice([
        {"reason": "x" * rng.choice([201, 1_000_000])},
        {"reason": 5}, {"why": "x"}, [], "go", 1,
    ])).encode()


def mutated(rng: random.Random, payload: bytes) -> bytes:
    data = bytearray(payload)
    for _ in range(rng.randint(1, 4)):
        op = rng.random()
        position = rng.randrange(len(data) + 1)
        if op < 0.4 and data:
            data[min(position, len(data) - 1)] = rng.randrange(256)
        elif op < 0.7:
            data.insert(position, rng.randrange(256))
        elif data:
            del data[min(position, len(data) - 1)]
    return bytes(data)


def cases(rng: random.Random):
    """(key, payload, expected ok or None where either is correct)."""
    params, optimize = "nighthawk/spot/cmd/params", "nighthawk/spot/cmd/optimize"
    for i in range(PAYLOADS):
        roll = rng.random()
        if roll < 0.25:
            yield params, json.dumps(valid_params(rng)).encode(), True
        elif roll < 0.55:
            yield params, invalid_params(rng), False
        elif roll < 0.65:
            yield optimize, invalid_optimize(rng), False
        elif roll < 0.75:
            yield rng.choice(["nighthawk/spot/cmd/reboot", "nighthawk/spot/cmd/params/x"]), b"{}", False
        elif roll < 0.85:
            yield params, bytes(rng.randrange(256) for _ in range(rng.randint(1, 64))), None
        else:
            yield params, mutated(rng, json.dumps(valid_params(rng)).encode()), None
    # A few forced episodes: valid, but each pauses the robot for an episode.
    for reason in ("fuzz 1", "fuzz 2"):
        yield optimize, json.dumps({"reason": reason}).encode(), True


def batches(all_cases):
    """(index of the first, cases) in flight together. A payload over 64 KiB goes alone: a
    client's own burst of megabyte queries overflows its Zenoh transmit queue, which then drops
    fragments and resets its link (seen with eclipse-zenoh 1.10.2), before the graph sees them."""
    start, batch = 0, []
    for index, case in enumerate(all_cases):
        if len(case[1]) > 65536 or len(batch) == BATCH:
            if batch:
                yield start, batch
            start, batch = index, []
        batch.append(case)
        if len(case[1]) > 65536:
            yield start, batch
            start, batch = index + 1, []
    if batch:
        yield start, batch


def status_of(session) -> dict:
    """The graph's status, waiting out a reset of this client's TLS link (see `unanswered`)."""
    deadline = time.monotonic() + 15
    while True:
        replies = list(session.get("nighthawk/spot/status", timeout=2.0))
        if replies and replies[0].ok is not None:
            return json.loads(replies[0].ok.payload.to_string())
        assert time.monotonic() < deadline, "the graph stopped answering status"


def reply_of(pending) -> tuple[bool, dict] | None:
    replies = list(pending)
    assert len(replies) <= 1, f"{len(replies)} replies to one query"
    if not replies:
        return None
    reply = replies[0]
    return reply.ok is not None, json.loads((reply.ok or reply.err).payload.to_bytes())


def test_hostile_payloads_are_each_rejected_or_applied_and_the_graph_survives(operator):
    session, process, log = operator
    rng = random.Random(20261217)
    memory = []
    outcomes = {True: 0, False: 0}
    # Queries that got no reply because the client's TLS link reset under this load (zenoh 1.10.2's
    # TLS link: "TX task failed: handshake not complete" in the graph's zenoh_transport debug log).
    # They may or may not have reached the bridge; each is sent again once the link is back.
    unanswered = 0
    batch_started = time.monotonic()
    for start, batch in batches(list(cases(rng))):
        time.sleep(max(0.0, BATCH_S - (time.monotonic() - batch_started)) if start else 0.0)
        batch_started = time.monotonic()
        pending = [session.get(key, payload=payload, timeout=10.0) for key, payload, _ in batch]
        for index, ((key, payload, expected), handler) in enumerate(zip(batch, pending), start):
            answer = reply_of(handler)
            if answer is None:
                unanswered += 1
                status_of(session)
                answer = reply_of(session.get(key, payload=payload, timeout=10.0))
            assert answer is not None, f"no reply to payload #{index} on {key}: {payload[:120]!r}"
            ok, reply = answer
            outcomes[ok] += 1
            if expected is not None:
                assert ok == expected, f"payload #{index} on {key}: {payload[:120]!r} → {reply}"
            if ok and key.endswith("/params"):
                sent = json.loads(payload)
                applied = json.loads(reply["detail"].removeprefix("params sent: "))
                assert applied.keys() == sent.keys(), (sent, applied)
        if len(memory) == 0 and start >= 1000 or start + len(batch) == PAYLOADS + 2:
            memory.append(rss_kib(process.pid))
    assert outcomes[True] > 2000 and outcomes[False] > 4000, outcomes
    assert unanswered <= PAYLOADS // 100, f"{unanswered} queries lost to link resets"
    status = status_of(session)
    for ok, count in (("commands_accepted", outcomes[True]), ("commands_rejected", outcomes[False])):
        assert count <= status[ok] <= count + unanswered, (ok, status[ok], count, unanswered)
    assert status["commands_dropped"] == {}, status["commands_dropped"]
    grown_mib = (memory[1] - memory[0]) / 1024
    assert grown_mib < 32, f"RSS grew {grown_mib:.1f} MiB over {PAYLOADS - 1000} payloads"
    assert process.poll() is None and "panicked" not in log.read_text()
    print(f"fuzz: {outcomes[True]} applied, {outcomes[False]} rejected, {unanswered} re-sent after a link "
          f"reset, RSS {memory[0] // 1024} → {memory[1] // 1024} MiB")


def test_a_flood_of_puts_is_rate_limited_and_the_drops_are_published(operator):
    _, process, log = operator
    # A session of its own: the fuzz's may have just come back from a link reset.
    session = zenoh.open(zenoh.Config.from_file("security/operator.json5"))
    try:
        reports = []
        subscriber = session.declare_subscriber(
            "nighthawk/spot/telemetry/command",
            lambda s: reports.append(json.loads(s.payload.to_string())))
        publisher = session.declare_publisher("nighthawk/spot/cmd/params",
                                              congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, "the bridge's command subscriber never reached this client"
            time.sleep(0.05)
        started = time.monotonic()
        for _ in range(30_000):
            publisher.put(b'{"unknown": 1}')
        sent_s = time.monotonic() - started
        # The report comes at the bridge's next heartbeat (1 s) and is restated once a second later.
        deadline = time.monotonic() + 10
        while not [r for r in reports if r["command"] == "rate-limit"] and time.monotonic() < deadline:
            time.sleep(0.1)
        subscriber.undeclare()
        status = status_of(session)
        dropped = status["commands_dropped"].get("nighthawk/spot/cmd/params", 0)
        assert dropped > 0, f"30 000 puts in {sent_s:.2f} s, none dropped: {status}"
        assert [r for r in reports if r["command"] == "rate-limit" and "dropped" in r["detail"]], \
            (len(reports), sent_s, reports[-3:])
    finally:
        session.close()
    assert process.poll() is None and "panicked" not in log.read_text()
