"""Zenoh's low-latency transport: the largest sample it carries, and a configuration file
that asks for it itself (swarm.transport). It closes a link on a sample larger than the
link's batch, so a part whose samples may not fit keeps the default transport, whether
``--low-latency`` or its file asked."""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

import zenoh

from agents.host import AgentHost, AgentOptions
from simulator.driver import SimDriver, SimOptions
from swarm.config import load_config
from swarm.transport import (
    LOW_LATENCY_MAX_SAMPLE,
    Endpoints,
    asks_low_latency,
    free_port,
    loopback_endpoint,
    low_latency_limit,
    zenoh_config,
)


def config_file(tmp_path: Path, body: str, gossip: str = "") -> Path:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "{ mode: 'peer', scouting: { multicast: { enabled: false }, " + gossip + " },"
        " listen: { endpoints: ['tcp/127.0.0.1:0'] }, " + body + " }"
    )
    return path


LOW_LATENCY_FILE = "transport: { unicast: { lowlatency: true, qos: { enabled: false } } }"


def lowlatency(endpoints: Endpoints) -> bool:
    return json.loads(zenoh_config(endpoints).get_json("transport/unicast/lowlatency"))


def test_the_limit_keeps_a_third_below_the_batch_size_and_32_kib_at_most():
    assert low_latency_limit(65535) == LOW_LATENCY_MAX_SAMPLE
    assert low_latency_limit(49152) == LOW_LATENCY_MAX_SAMPLE
    assert low_latency_limit(8192) == 5461
    assert low_latency_limit(2048) == 1365


def test_a_file_that_asks_for_it_is_checked_like_the_option(tmp_path, caplog):
    ask = Endpoints(config_file=config_file(tmp_path, LOW_LATENCY_FILE))
    assert asks_low_latency(ask) and not ask.low_latency
    small = SimDriver(load_config("paper", robots=3), SimOptions("ll", endpoints=ask))
    kept = small._endpoints()
    assert lowlatency(kept)
    # With the transport, the file's peers open their links one way (swarm.transport).
    strategy = json.loads(zenoh_config(kept).get_json("scouting/gossip/autoconnect_strategy"))
    assert strategy["peer"]["to_peer"] == "greater-zid"
    large = SimDriver(load_config("paper-x100", robots=100), SimOptions("ll", endpoints=ask))
    with caplog.at_level(logging.WARNING, logger="swarm.sim"):
        refused = large._endpoints()
    assert not asks_low_latency(refused)
    assert not lowlatency(refused)  # the file's own setting is turned off
    # Its peers may be on the transport: it opens its links one way as they do.
    strategy = json.loads(zenoh_config(refused).get_json("scouting/gossip/autoconnect_strategy"))
    assert strategy["peer"]["to_peer"] == "greater-zid"
    assert "more than the low-latency transport's 32768" in caplog.text
    plain = Endpoints(config_file=config_file(tmp_path, ""))
    assert not asks_low_latency(plain) and not lowlatency(plain)
    own = "gossip: { autoconnect_strategy: { peer: { to_peer: 'always' } } }"
    own_strategy = Endpoints(config_file=config_file(tmp_path, LOW_LATENCY_FILE, own))
    kept = zenoh_config(own_strategy).get_json("scouting/gossip/autoconnect_strategy")
    assert json.loads(kept)["peer"]["to_peer"] == "always"


def test_a_file_of_a_smaller_batch_size_lowers_the_limit(tmp_path):
    """A 3-robot command batch is about 100 bytes, the simulator's largest sample about
    3 KB: a batch size of 2048 takes the first and not the second."""
    cfg = load_config("paper", robots=3)
    small_batch = config_file(tmp_path, "transport: { link: { tx: { batch_size: 2048 } } }")
    ask = Endpoints(config_file=small_batch, low_latency=True)
    sim = SimDriver(cfg, SimOptions("ll", endpoints=ask))
    assert not lowlatency(sim._endpoints())
    host = AgentHost(cfg, AgentOptions(("r0", "r1", "r2"), "rl", 1, "ll", ask))
    assert lowlatency(host._endpoints())
    default_batch = Endpoints(config_file=config_file(tmp_path, ""), low_latency=True)
    assert lowlatency(SimDriver(cfg, SimOptions("ll", endpoints=default_batch))._endpoints())


def delivered(batch_size: int, sizes: list[int]) -> list[bool]:
    """Put a sample of each size from one low-latency session to another, both of
    ``batch_size``; whether each arrived (a lost one closes the link: wait for the next
    link before the next size)."""
    ep = loopback_endpoint(free_port())

    def session(**kw: tuple[str, ...]) -> zenoh.Session:
        cfg = zenoh_config(Endpoints(low_latency=True, **kw))
        cfg.insert_json5("transport/link/tx/batch_size", str(batch_size))
        return zenoh.open(cfg)

    a, b = session(listen=(ep,)), session(connect=(ep,))
    arrived: list[int] = []
    event = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        arrived.append(len(sample.payload.to_bytes()))
        event.set()

    sub = b.declare_subscriber("ll/size", on_sample)
    pub = a.declare_publisher("ll/size")

    def linked() -> bool:
        for _ in range(400):
            event.clear()
            pub.put(b"ping")
            if event.wait(0.05):
                return True
        return False

    results = []
    try:
        assert linked()
        for size in sizes:
            arrived.clear()
            event.clear()
            pub.put(b"x" * size)
            results.append(event.wait(2.0) and size in arrived)
            assert linked()
    finally:
        sub.undeclare()
        pub.undeclare()
        b.close()
        a.close()
    return results


def test_zenoh_carries_a_sample_at_the_limit_and_loses_one_over_the_batch_size():
    """The measurement the limit stands on, with real sessions: if Zenoh ever splits
    large samples on this transport, the second half fails and the check can go."""
    batch = 8192
    assert delivered(batch, [low_latency_limit(batch), batch + 100]) == [True, False]
