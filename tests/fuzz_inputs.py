"""Coverage-guided fuzzing (atheris) of what every process does with a received sample:
the decoders, the simulator's command and batch handling, an agent host's sense frames
and batches, and a hybrid agent's exchange queryable. Any exception but a counted drop
is a crash, which libFuzzer reports with a non-zero exit code.

python tests/fuzz_inputs.py -runs=20000   (tests/test_fuzz.py runs it)
"""

from __future__ import annotations

import contextlib
import logging
import sys

import atheris

# Not the compiled kernels, nor numba: numba compiles a kernel from its bytecode, which
# must be Python's own. The compiled readers of received samples (frames, batches) run
# all the same, uninstrumented, under the handlers that call them.
COMPILED = [
    "simulator.kernels",
    "simulator.step_kernels",
    "simulator.frames",
    "simulator.command_batches",
    "swarm.msgpack_kernels",
    "swarm.msgpack_writers",
    "agents.frame_kernels",
    "agents.behavior_kernels",
    "agents.tick_kernel",
    "agents.batch_kernel",
    "agents.frame_answer",
    "swarm.jit",
    "numba",
    "llvmlite",
]
with atheris.instrument_imports(exclude=COMPILED):
    from agents.behaviors import Sonars
    from agents.core import AgentCore, agent_rng
    from agents.exchange import KnowledgeExchange
    from agents.host import AgentHost, AgentOptions, _Agent
    from agents.tick_kernel import LAST_TICK
    from simulator.driver import SimDriver, SimOptions
    from swarm.config import load_config
    from swarm.drops import DropCounter
    from swarm.inbox import Inbound
    from swarm.inproc import InprocNetwork
    from swarm.keys import WorldKeys
    from swarm.messages import MESSAGE_TYPES, MessageError, decode

logging.disable(logging.CRITICAL)  # drops are logged: keep the fuzzer's output readable

CFG = load_config("paper")
KEYS = WorldKeys("fuzz")
SIM = SimDriver(CFG, SimOptions("fuzz"))
HOST = AgentHost(CFG, AgentOptions(("r0", "r1"), "hybrid", 1, "fuzz"))
BUS = InprocNetwork().open("fuzz")
for name in HOST.options.robots:
    agent = HOST.agents[name] = _Agent(BUS, KEYS.robot(name), True)
    exchange = KnowledgeExchange(
        BUS,
        KEYS,
        KEYS.robot(name),
        CFG,
        lambda stream, n=name: agent_rng(1, n, stream),
        DropCounter(logging.getLogger("fuzz")),
        HOST.local,
    )
    geometry = SIM.engine.sonar_geometry()
    agent.core = AgentCore(CFG, "hybrid", 1, name, Sonars.from_geometry(geometry), exchange)
QUERY = HOST.agents["r0"].core.exchange._on_query_for(KEYS.exchange_all)


def rl_host(bytes_alone: bool) -> AgentHost:
    """A host of rl agents, which answers plain ticks of a sense batch in one compiled
    call; ``bytes_alone``: its commands go as bytes, as over Zenoh, where the batch's
    bytes are read and answered in one call (agents.batch_kernel)."""
    host = AgentHost(CFG, AgentOptions(("r0", "r1"), "rl", 1, "fuzz"))
    for i, name in enumerate(host.options.robots):
        agent = host.agents[name] = _Agent(BUS, KEYS.robot(name), True)
        sonars = Sonars.from_geometry(SIM.engine.sonar_geometry())
        agent.core = AgentCore(CFG, "rl", 1, name, sonars, hot=host._table[i])
    host.cmd_batch = BUS.publisher(KEYS.cmd_batch("fuzz-rl"))
    host.cmd_batch.carries = not bytes_alone
    host._prepare_batched_ticks()
    assert host._batched and (host._answerer is not None) == bytes_alone
    return host


RL_HOST, RL_BYTES_HOST = rl_host(False), rl_host(True)

# An rl agent alone whose commands go as bytes, as over Zenoh: its frames are read and
# answered in one compiled call (agents.frame_answer).
ALONE = AgentHost(CFG, AgentOptions(("r0",), "rl", 1, "fuzz"))
ALONE_AGENT = ALONE.agents["r0"] = _Agent(BUS, KEYS.robot("r0"), False)
ALONE_AGENT.core = AgentCore(
    CFG, "rl", 1, "r0", Sonars.from_geometry(SIM.engine.sonar_geometry()), hot=ALONE._table[0]
)
for publisher in ALONE_AGENT.publishers():
    publisher.carries = False
ALONE.cmd_batch = None
ALONE._prepare_frame_ticks()
assert ALONE._answer_frame is not None


def alone_tick(data: bytes) -> None:
    ALONE._take_frame(ALONE_AGENT, KEYS.robot("r0").sense, data)
    ALONE._answer_taken_batch()
    agents = ALONE.due()
    if agents:
        ALONE.finish_tick(ALONE.share_tick(agents))


BATCHED_SAID = "a tick was answered in one call"
SAID: list[bool] = []


def batched_tick(host: AgentHost, data: bytes) -> None:
    host._take_batch(Inbound("batch", KEYS.sense_batch, data, True))
    host._answer_taken_batch()
    agents = host.due()  # a tick that was not plain: each agent answers alone
    if agents:
        host.finish_tick(host.share_tick(agents))
    answered = RL_HOST.batched_ticks and RL_BYTES_HOST.written_batches and ALONE.frame_ticks
    if answered and not SAID:
        print(BATCHED_SAID, file=sys.stderr)  # tests/test_fuzz.py looks for it
        SAID.append(True)


TARGETS = (
    lambda data: SIM._handle(Inbound("cmd", KEYS.robot("r0").cmd_vel, data, True)),
    lambda data: SIM._handle(Inbound("cmd", KEYS.robot("r1").cmd_task, data, True)),
    lambda data: SIM._handle(Inbound("batch", KEYS.cmd_batch("h"), data, True)),
    lambda data: HOST._take_frame(HOST.agents["r0"], KEYS.robot("r0").sense, data),
    lambda data: HOST._take_batch(Inbound("batch", KEYS.sense_batch, data, True)),
    QUERY,
    lambda data: batched_tick(RL_HOST, data),
    lambda data: batched_tick(RL_BYTES_HOST, data),
    alone_tick,
)
KINDS = tuple(MESSAGE_TYPES.values())
assert len(TARGETS) + len(KINDS) <= 32  # tests/test_fuzz.py's corpus holds 32 choices


def one_input(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    choice = fdp.ConsumeIntInRange(0, len(TARGETS) + len(KINDS) - 1)  # the last byte
    payload = fdp.ConsumeBytes(fdp.remaining_bytes())
    if choice < len(TARGETS):
        TARGETS[choice](payload)
    else:
        with contextlib.suppress(MessageError):
            decode(KINDS[choice - len(TARGETS)], payload)
    for host in (HOST, RL_HOST, RL_BYTES_HOST, ALONE):
        for agent in host.agents.values():
            agent.pending = None  # keep the state small between inputs
        host._any_pending = False
        host._batch_tick = host._batch_payload = host._frame_payload = None
    # As if the batched host had answered a tick before any: a valid batch that is not of
    # a whole second goes its one-call way, whatever the inputs before it were.
    RL_HOST._table[:, LAST_TICK] = -1.0
    RL_BYTES_HOST._table[:, LAST_TICK] = -1.0
    ALONE._table[:, LAST_TICK] = -1.0


if __name__ == "__main__":
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
