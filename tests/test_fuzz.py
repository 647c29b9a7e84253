"""Garbage on the wire: a running hybrid world (a simulator, one agent alone in its
process, two hosted together) gets random bytes, msgpack of the wrong shape, wrong
types, NaN and infinities, huge arrays and strings, stale and future ticks and replayed
samples on every key its processes listen on, and queries of the same on the exchange.
No process dies, the world keeps stepping, every drop is counted where a user sees it
(SimHealth, Telemetry.dropped), and the learning state stays sane."""

from __future__ import annotations

import math
import signal

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.messages import (
    SCHEMA_VERSION,
    CommandBatch,
    ExchangeQuery,
    SimHealth,
    TaskCommand,
    Telemetry,
    VelocityCommand,
    decode,
)
from swarm.recording.info import log_info
from tests.procs import Observer, ProcessGroup, new_endpoint

WID = "fuzz"
ROBOTS = ("r0", "r1", "r2")
KINDS = ("cmd_vel", "cmd_task", "cmd_batch", "sense", "sense_batch", "world_state")

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=300),
    st.binary(max_size=64),
)
structures = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=8), st.dictionaries(st.text(max_size=8), inner, max_size=8)
    ),
    max_leaves=30,
)


def _shaped(kind: str, fields: dict) -> bytes:
    return msgpack.packb({"_v": SCHEMA_VERSION, "_t": kind, **fields}, use_bin_type=True)


@st.composite
def payloads(draw: st.DrawFn, replays: list[bytes]) -> bytes:
    """One hostile payload: a choice of every way a sample can be wrong (or right but out
    of place: a replayed sample, a command for a tick long gone or far ahead)."""
    choice = draw(st.integers(0, 7))
    if choice == 0:
        return draw(st.binary(max_size=2000))
    if choice == 1:
        return msgpack.packb(draw(structures), use_bin_type=True)
    if choice == 2:  # the right kind, fields of the wrong type or value
        kind = draw(st.sampled_from(KINDS))
        names = ["tick", "time", "v", "w", "on", "robots", "frames", "task", "state", "odom", "f"]
        fields = draw(st.dictionaries(st.sampled_from(names), structures, max_size=10))
        return _shaped(kind, fields)
    if choice == 3:  # NaN and infinities where numbers go
        bad = draw(st.sampled_from([math.nan, math.inf, -math.inf, 1e308 * 10]))
        return _shaped("cmd_vel", {"tick": 1, "v": bad, "w": 0.0})
    if choice == 4:  # huge arrays and strings
        n = draw(st.sampled_from([5000, 100_000]))
        return _shaped(
            "cmd_batch",
            {"tick": 1, "robots": ["r0"] * n, "v": [0.0] * n, "w": [0.0] * n, "task": [0] * n},
        )
    if choice == 5:  # valid, for ticks long gone or far ahead
        tick = draw(st.sampled_from([-1, 0, 10**12, -(10**9)]))
        return draw(
            st.sampled_from(
                [
                    VelocityCommand(tick, 0.1, 0.2).encode(),
                    TaskCommand(tick, True).encode(),
                    CommandBatch(tick, ("r1", "nobody"), (0.1, 0.0), (0.0, 0.0), (1, -1)).encode(),
                ]
            )
        )
    if choice == 6 and replays:  # a sample seen on the wire earlier
        return draw(st.sampled_from(replays))
    return _shaped("sense", {"tick": 1, "time": "x" * 100_000})


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    procs = ProcessGroup(tmp_path_factory.mktemp("fuzz") / "logs")
    ep = new_endpoint()
    common = ["--world-id", WID, "--robots", "3", "--seed", "9"]
    procs.start("sim", "sim", *common, "--listen", ep, "--observer", "test")
    obs = Observer(ep, WID)
    log = procs.logs.parent / "session.zlog"
    procs.start("rec", "record", "--out", str(log), "--world-id", WID, "--connect", ep)
    telemetry: dict[str, list[Telemetry]] = {r: [] for r in ROBOTS}
    health: list[SimHealth] = []
    replays: list[bytes] = []

    def on_telemetry(sample: zenoh.Sample) -> None:
        robot = obs.keys.robot_of(str(sample.key_expr))
        telemetry[robot].append(decode(Telemetry, sample.payload.to_bytes()))

    def on_any(sample: zenoh.Sample) -> None:
        if len(replays) < 200:
            replays.append(sample.payload.to_bytes())

    obs.entities += [
        obs.session.declare_subscriber(obs.keys.all_telemetry, on_telemetry),
        obs.session.declare_subscriber(
            obs.keys.sim_health, lambda s: health.append(decode(SimHealth, s.payload.to_bytes()))
        ),
        obs.session.declare_subscriber(f"swarm/{WID}/robot/r0/**", on_any),
    ]
    agents = {"r0": ["--robot", "r0"], "r1": ["--robot", "r1", "--robot", "r2"]}
    for name, robots in agents.items():
        procs.start(name, "agent", *robots, "--mode", "hybrid", *common, "--connect", ep)
    try:
        obs.wait_for(lambda: obs.agents == set(ROBOTS), "the agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 5.0, "the world to run")
        yield procs, obs, telemetry, health, replays, log
    finally:
        obs.close()
        procs.stop_all()


def _targets(obs: Observer) -> list[str]:
    keys = [obs.keys.world_state, obs.keys.sense_batch, obs.keys.cmd_batch("fuzzer")]
    for r in ROBOTS:
        rk = obs.keys.robot(r)
        keys += [rk.cmd_vel, rk.cmd_task, rk.sense]
    return keys


def test_no_process_dies_every_drop_is_counted_and_the_learning_stays_sane(world):
    procs, obs, telemetry, health, replays, log = world
    publishers = [obs.session.declare_publisher(k) for k in _targets(obs)]
    obs.entities += publishers
    sent = {"samples": 0, "queries": 0}

    @settings(
        max_examples=120,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(data=st.data())
    def hammer(data: st.DataObject) -> None:
        payload = data.draw(payloads(list(replays)))
        for pub in publishers:
            pub.put(payload)
            sent["samples"] += 1
        scope = data.draw(st.sampled_from(["all", "cell"]))
        key = obs.keys.exchange_all if scope == "all" else obs.keys.exchange_cell(2, 2)
        for reply in obs.session.get(key, payload=payload, timeout=2.0):
            _ = reply.ok  # whatever comes back; the agents must merely survive
        sent["queries"] += 1

    hammer()
    # A well-formed but hostile offer too: peers may fuse it, and must stay in [0, 1].
    offer = ExchangeQuery(10**9, "range", (1.0, 0.0), 1e7, 2.0, 2.0).encode()
    list(obs.session.get(obs.keys.exchange_all, payload=offer, timeout=2.0))
    assert sent["samples"] >= 120 * len(publishers)

    # Everyone is still there, and the world still steps in lockstep.
    for name in ("sim", "r0", "r1", "rec"):
        assert procs.procs[name].poll() is None, procs.log(name)
    t = obs.sim_time("r0")
    obs.wait_for(lambda: obs.sim_time("r0") >= t + 10.0, "the world to go on after the fuzz")
    obs.wait_for(lambda: health and health[-1].dropped > 0, "the simulator's drop count")
    obs.wait_for(
        lambda: all(telemetry[r] and telemetry[r][-1].dropped > 0 for r in ROBOTS),
        "every agent's drop count in its telemetry",
    )
    reasons = dict(zip(health[-1].reasons, health[-1].counts))
    assert reasons.get("invalid", 0) > 0
    for r in ROBOTS:
        for tel in telemetry[r]:
            assert all(0.0 <= x <= 1.0 for x in tel.thresholds)
            assert all(math.isfinite(q) for q in tel.q)
        for status in obs.status[r]:
            assert all(0.0 <= level <= 1.0 for level in status.levels)

    procs.procs["sim"].send_signal(signal.SIGTERM)
    obs.wait_for(obs.ended, "the end of the world")
    for name in ("sim", "r0", "r1", "rec"):
        assert procs.wait(name) == 0, procs.log(name)
    # The recorder kept everything, garbage included, in a log that reads back whole.
    info = log_info(log)
    assert info.issues == []
    assert info.counts[f"swarm/{WID}/robot/r0/cmd/vel"] > 120


def test_coverage_guided_fuzzing_of_every_input_handler_finds_no_crash(tmp_path):
    """atheris (libFuzzer) mutates valid samples of every kind into whatever breaks a
    handler; tests/fuzz_inputs.py turns anything but a counted drop into a crash."""
    pytest.importorskip("atheris", reason="atheris has no wheel for this platform")
    import subprocess
    import sys
    from pathlib import Path

    from simulator.engine import Engine
    from swarm.config import load_config
    from tests.test_unit_messages import SAMPLES

    corpus = tmp_path / "corpus"
    corpus.mkdir()
    # The fuzz target reads its choice (a handler, or a kind to decode) from the input's
    # last byte (atheris takes integers from the end), the payload from the rest: every
    # choice of each sample, and of a world's sense batches and frames, which a batched
    # host and an agent alone can answer in one call.
    choices = range(32)  # more than tests/fuzz_inputs.py has handlers and kinds
    engine = Engine(load_config("paper").world, 1)
    batches = []
    for _ in range(4):
        frames = engine.frames_and_layouts(False)[0]
        batches += [engine.last_sense_batch(), frames[0]]
        engine.step()
    payloads = [message.encode() for message in SAMPLES.values()] + batches
    for i, payload in enumerate(payloads):
        for choice in choices:
            (corpus / f"{i}-{choice}").write_bytes(payload + bytes([choice]))
    script = Path(__file__).with_name("fuzz_inputs.py")
    done = subprocess.run(
        [sys.executable, str(script), "-runs=15000", "-max_len=8192", str(corpus)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Done 15000 runs" in done.stderr
    assert "a tick was answered in one call" in done.stderr  # the batched host's path
