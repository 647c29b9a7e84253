"""The knowledge exchange between real agent processes over Zenoh (hybrid mode)."""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import msgpack
import zenoh

from agents.core import initial_thresholds
from swarm.config import load_config
from swarm.messages import SCHEMA_VERSION, ExchangeQuery, decode
from tests.procs import Observer, new_endpoint

ROOT = Path(__file__).resolve().parents[1]

V = SCHEMA_VERSION  # of the hand-made payloads below


def world_file(
    tmp_path: Path,
    spawn: list[tuple[float, float]],
    consumption: float | None = None,
    period: float = 1.0,
) -> Path:
    text = f"[world]\nrobots = {len(spawn)}\nspawn_points = {[list(p) for p in spawn]}\n"
    if consumption is not None:
        text += (
            f"[world.resources]\nconsumption_min = {consumption}\nconsumption_max = {consumption}\n"
        )
    text += f"[exchange]\nperiod_s = {period}\n"
    path = tmp_path / "world.toml"
    path.write_text(text)
    return path


def hybrid_run(tmp_path: Path, world: Path, duration: float, seed: int = 3) -> tuple[dict, list]:
    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "run",
            "--mode",
            "hybrid",
            "--world",
            str(world),
            "--robots",
            str(len(load_config(world).world.names())),
            "--duration",
            str(duration),
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--no-progress",
            "--no-plots",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, done.stderr
    with (out / "exchanges.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return json.loads((out / "summary.json").read_text()), rows


def test_two_agents_within_the_radius_exchange_and_both_change(tmp_path):
    world = world_file(tmp_path, [(1.0, 1.0), (2.0, 1.0)])  # 1 m apart, radius 1.5 m
    summary, rows = hybrid_run(tmp_path, world, duration=3.0)
    roles = {(r["robot"], r["role"]) for r in rows if int(r["peers"]) == 1}
    assert {role for _, role in roles} == {"asker", "peer"}
    assert {robot for robot, _ in roles} == {"r0", "r1"}
    cfg = load_config(world)
    for robot in summary["robots"]:
        assert robot["thresholds"] != initial_thresholds(cfg, 3, robot["name"])
        assert all(0.0 <= t <= 1.0 for t in robot["thresholds"])
    for r in rows:  # each fusion weighs the two by expert state; weights sum to 1
        weights = [float(w) for w in r["weights"].split()]
        assert len(weights) == 2 and abs(sum(weights) - 1) < 1e-9


def test_two_agents_outside_the_radius_never_exchange(tmp_path):
    world = world_file(tmp_path, [(1.0, 1.0), (7.0, 5.0)])  # 7.2 m apart
    summary, rows = hybrid_run(tmp_path, world, duration=4.0)
    assert rows == []
    cfg = load_config(world)
    for robot in summary["robots"]:
        assert robot["thresholds"] == initial_thresholds(cfg, 3, robot["name"])
        assert robot["exchanges"] == {"asker": 0, "peer": 0, "death": 0}


def test_a_death_fuses_the_thresholds_of_all_agents(tmp_path):
    # Tanks empty in 1 / 0.3 = 3.3 s; far apart, so that only the death exchange happens.
    world = world_file(
        tmp_path, [(1.0, 1.0), (7.0, 5.0), (7.0, 1.0)], consumption=0.3, period=1000.0
    )
    summary, rows = hybrid_run(tmp_path, world, duration=5.0)
    deaths = [r for r in rows if r["role"] == "death"]
    assert {r["robot"] for r in deaths} == {"r0", "r1", "r2"}
    assert all(int(r["peers"]) == 2 for r in deaths)  # D = A: itself and both others
    assert all(len(r["weights"].split()) == 3 for r in deaths)
    assert summary["totals"]["exchanges"]["death"] == len(deaths)


def hostile_peer(obs: Observer, seen: list):
    """A peer that records every query and answers each with garbage of many kinds."""
    garbage = [
        b"\x00\x01",
        msgpack.packb(
            {
                "_v": V,
                "_t": "exchange_answer",
                "tick": 0,
                "thresholds": [float("nan"), 0.5],
                "expert": 10.0,
            }
        ),
        msgpack.packb(
            {"_v": V, "_t": "exchange_answer", "tick": 0, "thresholds": [0.5, 1.5], "expert": 10.0}
        ),
        msgpack.packb(
            {"_v": V, "_t": "exchange_answer", "tick": 0, "thresholds": [0.5, 0.5], "expert": -3.0}
        ),
        msgpack.packb(
            {"_v": V, "_t": "exchange_answer", "tick": 0, "thresholds": [0.5, 0.5], "expert": 1e300}
        ),
        msgpack.packb(
            {"_v": V, "_t": "exchange_answer", "tick": 0, "thresholds": ["a", 0.5], "expert": 1.0}
        ),
    ]

    def on_query(query):
        payload = query.payload.to_bytes() if query.payload is not None else b""
        seen.append((str(query.key_expr), payload))
        tick = decode(ExchangeQuery, payload).tick
        for g in garbage:
            query.reply(str(query.key_expr), g)
        good_shape = msgpack.unpackb(garbage[1])
        good_shape["tick"] = tick
        good_shape["extra"] = 1  # extra field: still garbage
        query.reply(str(query.key_expr), msgpack.packb(good_shape))
        query.reply(str(query.key_expr), msgpack.packb({**good_shape}) + b"tail")
        query.drop()

    return obs.session.declare_queryable(f"{obs.keys.prefix}/exchange/**", on_query)


def test_a_hostile_peer_changes_nothing_and_is_counted_and_the_wire_is_anonymous(procs, tmp_path):
    world = world_file(tmp_path, [(1.0, 1.0)], period=1.0)
    ep, wid = new_endpoint(), "hostile"
    procs.start(
        "sim",
        "sim",
        "--world",
        str(world),
        "--world-id",
        wid,
        "--listen",
        ep,
        "--observer",
        "test",
        "--seed",
        "3",
    )
    obs = Observer(ep, wid)
    seen: list = []
    obs.entities.append(hostile_peer(obs, seen))
    events = obs.exchange_events("r0")
    try:
        procs.start(
            "r0",
            "agent",
            "--robot",
            "r0",
            "--mode",
            "hybrid",
            "--world",
            str(world),
            "--world-id",
            wid,
            "--connect",
            ep,
            "--seed",
            "3",
        )
        obs.wait_for(lambda: obs.agents == {"r0"}, "the agent")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 5.0, "5 simulated seconds")
        # Ask the agent ourselves, as a peer would, and look at its answer: of a tick it
        # still keeps (the world has moved on a little since this status sample).
        tick = round(obs.sim_time("r0") / 0.1)
        query = ExchangeQuery(tick, "all", (0.5, 0.5), 1.0, 1.0, 1.0)
        answers = [
            r.ok
            for r in obs.session.get(
                obs.keys.exchange_all,
                payload=query.encode(),
                timeout=10,
                allowed_destination=zenoh.Locality.REMOTE,  # not our own hostile queryable
            )
            if r.ok is not None
        ]
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end of the world")
        assert procs.wait("r0") == 0 and procs.wait("sim") == 0
    finally:
        obs.close()
    asks = [e for e in events if e.role == "asker"]
    assert len(asks) >= 4  # one per simulated second
    for e in asks:
        # 8 bad answers to each of the 9 cell queries (the hostile peer listens on all)
        assert e.peers == 0 and e.dropped == 8 * 9 and e.before == e.after
    cfg = load_config(world)
    assert list(asks[-1].after) == initial_thresholds(cfg, 3, "r0")
    # The wire: keys are places, payloads carry knowledge and a position, never a name.
    assert seen
    for key, payload in seen:
        assert re.fullmatch(rf"swarm/{wid}/exchange/(cell/-?\d+/-?\d+|all)", key), key
        fields = msgpack.unpackb(payload)
        assert set(fields) == {"_v", "_t", "tick", "scope", "thresholds", "expert", "x", "y"}
        assert b"r0" not in payload and ep.encode() not in payload
    assert len(answers) == 1
    answer = msgpack.unpackb(answers[0].payload.to_bytes())
    assert set(answer) == {"_v", "_t", "tick", "thresholds", "expert"}
    assert str(answers[0].key_expr) == f"swarm/{wid}/exchange/all"


def test_the_agent_code_never_reads_who_answered():
    import inspect

    from swarm.bus import ZenohBus
    from swarm.inproc import InprocNetwork

    sources = {path: (ROOT / path).read_text() for path in ("agents/exchange.py", "agents/host.py")}
    # The transport's query path: what an asker gets back is (key, payload), nothing else.
    sources["ZenohBus.query"] = inspect.getsource(ZenohBus.query)
    sources["InprocNetwork._query"] = inspect.getsource(InprocNetwork._query)
    for where, source in sources.items():
        for word in ("zid", "source_info", "replier_id", "source_id", "peer_id"):
            assert word not in source, (where, word)


def test_an_agent_joining_mid_run_takes_part(procs, tmp_path):
    world = world_file(
        tmp_path, [(1.0, 1.0), (7.0, 5.0), (7.0, 1.0)], consumption=0.05, period=1000.0
    )
    ep, wid = new_endpoint(), "join"
    procs.start(
        "sim",
        "sim",
        "--world",
        str(world),
        "--world-id",
        wid,
        "--listen",
        ep,
        "--no-wait-for-agents",
        "--observer",
        "test",
        "--seed",
        "3",
    )
    obs = Observer(ep, wid)
    events = obs.exchange_events("r2")
    common = ["--mode", "hybrid", "--world", str(world), "--world-id", wid, "--connect", ep]
    try:
        for r in ("r0", "r1"):
            procs.start(r, "agent", "--robot", r, *common)
        obs.wait_for(lambda: obs.agents == {"r0", "r1"}, "two agents")
        obs.declare_observer_token()
        obs.wait_for(lambda: obs.sim_time("r0") >= 30.0, "30 s with two agents")
        procs.start("r2", "agent", "--robot", "r2", *common)
        obs.wait_for(lambda: "r2" in obs.agents, "the third agent")
        # Its robot dies within 20 s of full tanks: it then asks everyone, D = A.
        obs.wait_for(lambda: any(e.role == "death" for e in events), "r2's death exchange")
        death = next(e for e in events if e.role == "death")
        assert death.peers == 2
        procs.procs["sim"].send_signal(signal.SIGTERM)
        obs.wait_for(obs.ended, "the end")
    finally:
        obs.close()


def test_a_seeded_hybrid_run_is_the_same_every_time(tmp_path):
    world = world_file(tmp_path, [(1.0, 1.0), (2.0, 1.0), (1.5, 2.0)], period=5.0)
    results = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        summary, rows = hybrid_run(tmp_path / name, world, duration=60.0, seed=5)
        results.append((summary, rows, (tmp_path / name / "run" / "metrics.csv").read_text()))
    (sa, ra, ma), (sb, rb, mb) = results
    assert len(ra) > 0  # there were exchanges to get right
    assert ra == rb and ma == mb
    for key in ("robots", "totals"):
        assert sa[key] == sb[key]


def test_a_peer_that_never_answers_is_cut_off_by_the_timeout(procs, tmp_path):
    world = world_file(tmp_path, [(1.0, 1.0)], period=1.0)
    (tmp_path / "slow.toml").write_text(world.read_text() + "timeout_s = 0.2\n")
    world = tmp_path / "slow.toml"
    ep, wid = new_endpoint(), "slow"
    procs.start(
        "sim",
        "sim",
        "--world",
        str(world),
        "--world-id",
        wid,
        "--listen",
        ep,
        "--duration",
        "4",
        "--observer",
        "test",
    )
    obs = Observer(ep, wid)
    held: list = []  # queries we keep and never answer: the asker can only time out
    obs.entities.append(
        obs.session.declare_queryable(f"{obs.keys.prefix}/exchange/**", held.append)
    )
    events = obs.exchange_events("r0")
    try:
        procs.start(
            "r0",
            "agent",
            "--robot",
            "r0",
            "--mode",
            "hybrid",
            "--world",
            str(world),
            "--world-id",
            wid,
            "--connect",
            ep,
        )
        obs.wait_for(lambda: obs.agents == {"r0"}, "the agent")
        obs.declare_observer_token()
        obs.wait_for(obs.ended, "the end of the world, despite the silent peer")
        assert procs.wait("r0") == 0 and procs.wait("sim") == 0
        assert len({q.payload.to_bytes() for q in held}) >= 3  # it asked every second
        assert events == []  # no answer, so no fusion
    finally:
        for q in held:
            q.drop()
        obs.close()
