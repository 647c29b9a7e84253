"""simulator.driver: a tick's frames go out one by one only to whoever takes them so, the
sense batch to hosts, and a frame or a batch sent again is the one sent at the tick's
start (on the in-process bus, its publishers made to send bytes alone, as over Zenoh)."""

from __future__ import annotations

from simulator.driver import SimDriver, SimOptions
from swarm.config import load_config
from swarm.inbox import Inbox
from swarm.inproc import InprocNetwork
from swarm.keys import WorldKeys
from swarm.messages import SenseBatch, decode

KEYS = WorldKeys("frames")


def declared_driver(network: InprocNetwork) -> SimDriver:
    sim = SimDriver(load_config("paper", robots=3), SimOptions("frames"))
    declared: list = []
    faces: list = []
    sim._declare(network.open("sim"), declared, faces)
    sim.faces = faces
    for face in faces:
        face.sense.carries = False  # the bytes alone, as over Zenoh
    return sim


def test_a_host_gets_the_batch_and_a_single_agent_its_frame_and_both_again_the_same():
    network = InprocNetwork(verify=False)
    sim = declared_driver(network)
    inbox = Inbox()
    host = network.open("host")
    host.subscribe(KEYS.sense_batch, inbox, "batch")
    host.subscribe(KEYS.robot("r1").sense, inbox, "sense")
    assert sim.batch_pub.refresh() and sim.faces[1].sense.refresh()
    sim.engine.step()
    sim._publish_tick()
    first = {item.tag: item.payload for item in inbox.drain()}
    batch = decode(SenseBatch, first["batch"])
    assert (batch.tick, batch.robots) == (sim.engine.tick, sim.engine.names)
    assert batch.frames[1] == first["sense"] == sim.engine.sense(1).encode()
    sim.engine.resources.levels[1] = 0.5  # the state changed: the frames sent stay
    sim._resend({"r1"})
    assert {item.tag: item.payload for item in inbox.drain()} == first


def test_with_only_hosts_no_frame_is_split_out_and_a_resend_still_has_them():
    network = InprocNetwork(verify=False)
    sim = declared_driver(network)
    inbox = Inbox()
    network.open("host").subscribe(KEYS.sense_batch, inbox, "batch")
    assert sim.batch_pub.refresh()
    sim._publish_tick()
    assert sim._tick_frames is None
    (sent,) = inbox.drain()
    sim.engine.resources.levels[0] = 0.5
    sim._resend({"r0", "r2"})
    (again,) = inbox.drain()
    assert again.payload == sent.payload
    assert sim._tick_frames == list(decode(SenseBatch, sent.payload).frames)
