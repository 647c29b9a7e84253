"""Unit tests of the message schemas (msgpack encoding, strict decoding) and the config."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import fields
from typing import get_args, get_type_hints

import msgpack
import pytest

from swarm.config import (
    ConfigError,
    Station,
    SwarmConfig,
    load_config,
    with_robots,
)
from swarm.inbox import Inbound
from swarm.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Clock,
    CommandBatch,
    ExchangeAnswer,
    ExchangeEvent,
    ExchangeQuery,
    Fiducial,
    Fiducials,
    MessageError,
    Odometry,
    Power,
    RobotEvent,
    RobotStatus,
    SenseBatch,
    SenseFrame,
    SimHealth,
    SonarGeometry,
    SonarPose,
    SonarScan,
    StatusBatch,
    TaskCommand,
    TaskState,
    Telemetry,
    VelocityCommand,
    WorldState,
    decode,
    decode_any,
)

ODOM = Odometry(1.5, 2.0, 3.0, -0.5, 0.25, -0.1)
SONAR = SonarScan(1.5, (0.5, 5.0, 1.25))
FIDS = Fiducials(
    1.5,
    (Fiducial("station_R", 1, 2.0, 0.5), Fiducial("robot", -1, 1.0, -3.0)),
)
POWER = Power(1.5, ("R", "B"), (0.5, 1.0), (True, False))
TASK = TaskState(1.5, True, False, 3.0)

SAMPLES = {
    "clock": Clock(15, 1.5),
    "world_state": WorldState(
        "running", 0, 0.0, 42, 0.1, ("r0", "r1"), "lockstep", {"name": "paper", "robots": 2}
    ),
    "odometry": ODOM,
    "sonar": SONAR,
    "sonar_geometry": SonarGeometry(
        (SonarPose(0.22, 0.04, 0.17), SonarPose(0.22, -0.04, -0.17)), 0.0, 5.0, 0.26
    ),
    "fiducials": FIDS,
    "power": POWER,
    "task_state": TASK,
    "robot_status": RobotStatus(1.5, True, 10.0, 2.0, 1, 5.0, 1.0, 2.0, 0.1, (0.5, 0.6), True),
    "robot_event": RobotEvent(1.5, "death", 1, 10.0, 2.0, 1.0, 2.0),
    "sense": SenseFrame(15, 1.5, ODOM, SONAR, FIDS, POWER, TASK, 1.5, 0),
    "sense_batch": SenseBatch(
        15, 1.5, ("r0",), (SenseFrame(15, 1.5, ODOM, SONAR, FIDS, POWER, TASK, 1.5, 0).encode(),)
    ),
    "status_batch": StatusBatch(
        10,
        1.0,
        ("r0", "r1"),
        (
            RobotStatus(1.0, True, 1.0, 0.0, 0, 0.0, 1.0, 2.0, 0.1, (0.5, 0.6), True).encode(),
            RobotStatus(1.0, True, 1.0, 0.5, 2, 3.0, 4.0, 5.0, -0.1, (1.0, 0.0), False).encode(),
        ),
    ),
    "cmd_batch": CommandBatch(15, ("r0", "r1"), (0.5, 0.0), (-0.2, 0.1), (-1, 1)),
    "cmd_vel": VelocityCommand(15, 0.5, -0.2),
    "sim_health": SimHealth(15, 1.5, 3, ("invalid", "unknown robot"), (2, 1)),
    "cmd_task": TaskCommand(15, True),
    "telemetry": Telemetry(
        15, 1.5, "rl", 4, "work", True, 0.5, (0.3, 0.4), 1.0, 0.3, 5, (0.0,) * 27, 0, False, 0
    ),
    "exchange_query": ExchangeQuery(300, "range", (0.3, 0.6), 42.0, 1.0, 2.0),
    "exchange_answer": ExchangeAnswer(300, (0.2, 0.7), 120.5),
    "exchange_event": ExchangeEvent(301, 30.1, "asker", 1, (0.3, 0.6), (0.25, 0.65), (0.3, 0.7), 0),
}


def unpack(msg) -> dict:
    return msgpack.unpackb(msg.encode(), raw=False)


def pack(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def rejects(cls, obj, match: str | None = None) -> None:
    with pytest.raises(MessageError, match=match):
        decode(cls, pack(obj))


def slot(cls, obj, path):
    """The container and key of the field at ``path`` (field names, and indices into
    arrays) in an unpacked payload of ``cls``, in either layout: by name in a map, by
    position in the ``"f"`` array of a positional kind."""
    node, kind, keys = (obj["f"] if cls.POSITIONAL else obj), cls, []
    for step in path:
        if isinstance(step, int):
            keys.append(step)
            kind = get_args(kind)[0]
        else:
            names = [f.name for f in fields(kind)]
            keys.append(names.index(step) if cls.POSITIONAL else step)
            kind = get_type_hints(kind)[step]
    for key in keys[:-1]:
        node = node[key]
    return node, keys[-1]


def set_field(cls, obj, path, value) -> None:
    node, key = slot(cls, obj, path)
    node[key] = value


# what a decoder says of a field that is missing or unknown, by layout
MISSING = {False: "missing field", True: "expected an array of the"}
UNKNOWN = {False: "unknown field 'bogus'", True: "expected an array of the"}


# ---- round trips ------------------------------------------------------------------------------


def test_samples_cover_every_kind():
    assert set(SAMPLES) == set(MESSAGE_TYPES)
    for kind, msg in SAMPLES.items():
        assert kind == msg.KIND
        assert MESSAGE_TYPES[kind] is type(msg)


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_round_trip(kind):
    msg = SAMPLES[kind]
    data = msg.encode()
    assert isinstance(data, bytes)
    back = decode(type(msg), data)
    assert back == msg
    assert type(back) is type(msg)
    assert back.encode() == data


def test_the_kept_packer_packs_as_msgpack_packs_and_an_error_does_not_stay_in_it():
    from swarm.messages import _packer

    for message in SAMPLES.values():
        if message.POSITIONAL:
            out = {"_v": SCHEMA_VERSION, "_t": message.KIND, "f": message._to_fields()}
        else:
            out = {**message._to_map(), "_v": SCHEMA_VERSION, "_t": message.KIND}
        assert message.encode() == msgpack.packb(out, use_bin_type=True)
        with pytest.raises(TypeError):
            _packer().pack({"half": [1, 2, object()]})


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_decode_any_dispatches_on_kind(kind):
    msg = SAMPLES[kind]
    back = decode_any(msg.encode())
    assert type(back) is type(msg)
    assert back == msg


def test_wire_format_header_and_nesting():
    obj = unpack(SAMPLES["fiducials"])
    assert obj["_v"] == SCHEMA_VERSION == 2
    assert obj["_t"] == "fiducials"
    assert obj["detections"][1] == {"kind": "robot", "id": -1, "range": 1.0, "bearing": -3.0}
    assert "_t" not in obj["detections"][1]


def test_sense_frames_are_positional():
    """A sense frame's fields go as one array in declaration order, nested messages as
    arrays of theirs: the layout docs/protocol.md gives."""
    obj = unpack(SAMPLES["sense"])
    assert obj == {
        "_v": 2,
        "_t": "sense",
        "f": [
            15,
            1.5,
            [1.5, 2.0, 3.0, -0.5, 0.25, -0.1],
            [1.5, [0.5, 5.0, 1.25]],
            [1.5, [["station_R", 1, 2.0, 0.5], ["robot", -1, 1.0, -3.0]]],
            [1.5, ["R", "B"], [0.5, 1.0], [True, False]],
            [1.5, True, False, 3.0],
            1.5,
            0,
        ],
    }


@pytest.mark.parametrize("obj", [{"_v": 2, "_t": "sense"}, {"_v": 2, "_t": "sense", "odom": []}])
def test_reject_sense_frame_without_its_array(obj):
    rejects(SenseFrame, obj, "its fields go as one array")


def test_decoded_tuples_and_floats():
    obj = unpack(ODOM)
    obj["x"] = 2  # an integer is a fine number
    back = decode(Odometry, pack(obj))
    assert back.x == 2.0 and type(back.x) is float
    scan = decode(SonarScan, SONAR.encode())
    assert isinstance(scan.ranges, tuple)


def test_empty_tuples_round_trip():
    msg = Fiducials(0.0, ())
    assert decode(Fiducials, msg.encode()) == msg


# ---- rejections -----------------------------------------------------------------------------


@pytest.mark.parametrize("data", [b"\xc1", b"", b"\x92\x01", b"\xde\x00"])
def test_reject_non_msgpack(data):
    with pytest.raises(MessageError):
        decode(Clock, data)
    with pytest.raises(MessageError):
        decode_any(data)


@pytest.mark.parametrize("payload", [[1, 2], 3, "clock", None])
def test_reject_msgpack_that_is_not_a_map(payload):
    with pytest.raises(MessageError):
        decode(Clock, pack(payload))
    with pytest.raises(MessageError):
        decode_any(pack(payload))


@pytest.mark.parametrize("extra", [b"\x00", b"\xc0", SAMPLES["clock"].encode()])
def test_reject_trailing_bytes(extra):
    data = SAMPLES["clock"].encode() + extra
    with pytest.raises(MessageError):
        decode(Clock, data)
    with pytest.raises(MessageError):
        decode_any(data)


@pytest.mark.parametrize("version", [0, 1, 3, -1, "2", None, [2]])
def test_reject_wrong_schema_version(version):
    obj = unpack(SAMPLES["clock"])
    obj["_v"] = version
    rejects(Clock, obj, "schema version")
    with pytest.raises(MessageError):
        decode_any(pack(obj))


def test_reject_missing_schema_version():
    obj = unpack(SAMPLES["clock"])
    del obj["_v"]
    rejects(Clock, obj, "schema version")


@pytest.mark.parametrize("version", [True, 1.0])
def test_reject_schema_version_of_wrong_type(version):
    # the version is an integer field like any other: true and 1.0 are not version 1
    obj = unpack(SAMPLES["clock"])
    obj["_v"] = version
    rejects(Clock, obj)


def test_reject_wrong_kind():
    with pytest.raises(MessageError, match="kind"):
        decode(Clock, SAMPLES["odometry"].encode())
    with pytest.raises(MessageError, match="kind"):
        decode(SenseFrame, SAMPLES["power"].encode())
    obj = unpack(SAMPLES["clock"])
    del obj["_t"]
    rejects(Clock, obj, "kind")
    with pytest.raises(MessageError, match="kind"):
        decode_any(pack(obj))


@pytest.mark.parametrize("kind", ["bogus", "", 7, None])
def test_decode_any_rejects_unknown_kind(kind):
    obj = unpack(SAMPLES["clock"])
    obj["_t"] = kind
    with pytest.raises(MessageError, match="unknown message kind"):
        decode_any(pack(obj))


@pytest.mark.parametrize(
    ("kind", "name"),
    [(k, f) for k, m in sorted(SAMPLES.items()) for f in m.__dataclass_fields__],
)
def test_reject_missing_field(kind, name):
    cls = type(SAMPLES[kind])
    obj = unpack(SAMPLES[kind])
    node, key = slot(cls, obj, (name,))
    del node[key]
    rejects(cls, obj, MISSING[cls.POSITIONAL])


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_reject_extra_top_level_field(kind):
    obj = unpack(SAMPLES[kind])
    obj["bogus"] = 1
    rejects(type(SAMPLES[kind]), obj, "unknown field 'bogus'")


@pytest.mark.parametrize(
    ("kind", "path"),
    [
        ("sense", ("odom",)),
        ("sense", ("power",)),
        ("sense", ("fiducials",)),
        ("sense", ("fiducials", "detections", 0)),
        ("fiducials", ("detections", 1)),
        ("sonar_geometry", ("poses", 0)),
    ],
)
def test_reject_extra_nested_field(kind, path):
    cls = type(SAMPLES[kind])
    obj = unpack(SAMPLES[kind])
    node, key = slot(cls, obj, path)
    node = node[key]
    if isinstance(node, dict):
        node["bogus"] = 0.0
    else:
        node.append(0.0)
    rejects(cls, obj, UNKNOWN[cls.POSITIONAL])


def test_reject_extra_positional_field_at_the_top():
    obj = unpack(SAMPLES["sense"])
    obj["f"].append(0)
    rejects(SenseFrame, obj, r"sense: expected an array of the 9 fields \(tick, time, odom")


def test_reject_missing_nested_field():
    obj = unpack(SAMPLES["fiducials"])
    del obj["detections"][0]["bearing"]
    rejects(Fiducials, obj, "missing field 'bearing'")
    obj = unpack(SAMPLES["sense"])
    node, key = slot(SenseFrame, obj, ("fiducials", "detections", 0))
    del node[key][3]
    rejects(SenseFrame, obj, r"sense.fiducials.detections: expected an array of the 4 fields")
    obj = unpack(SAMPLES["sense"])
    node, key = slot(SenseFrame, obj, ("task",))
    del node[key][3]
    rejects(SenseFrame, obj, r"sense.task: expected .* \(time, in_area, working, points\)")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(
    ("kind", "path"),
    [
        ("odometry", ("x",)),
        ("clock", ("time",)),
        ("sonar", ("ranges", 0)),
        ("power", ("levels", 1)),
        ("sense", ("odom", "yaw")),
        ("sense", ("fiducials", "detections", 0, "bearing")),
        ("cmd_vel", ("v",)),
        ("telemetry", ("q", 5)),
    ],
)
def test_reject_non_finite_floats(kind, path, bad):
    obj = unpack(SAMPLES[kind])
    set_field(type(SAMPLES[kind]), obj, path, bad)
    rejects(type(SAMPLES[kind]), obj, "finite")


@pytest.mark.parametrize(
    ("kind", "name", "value"),
    [
        ("odometry", "x", "1.0"),  # string for float
        ("odometry", "x", True),  # bool for float
        ("odometry", "x", None),
        ("odometry", "x", [1.0]),
        ("clock", "tick", 1.0),  # float for int
        ("clock", "tick", True),  # bool for int
        ("clock", "tick", "1"),
        ("robot_status", "deaths", False),
        ("cmd_task", "on", 1),  # int for bool
        ("cmd_task", "on", "true"),
        ("task_state", "in_area", 0.0),
        ("robot_event", "event", 1),  # int for string
        ("telemetry", "mode", ["rl"]),
        ("sonar", "ranges", 1.0),  # number for array
        ("sonar", "ranges", "5.0"),
        ("power", "resources", "RB"),
        ("world_state", "info", [1, 2]),  # array for map
        ("sense", "odom", 1.0),  # number for nested message
        ("sense", "power", [0.5, 0.5]),
    ],
)
def test_reject_wrong_types(kind, name, value):
    obj = unpack(SAMPLES[kind])
    set_field(type(SAMPLES[kind]), obj, (name,), value)
    rejects(type(SAMPLES[kind]), obj, "expected")


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("tick",), 1.0),
        (("odom", "x"), "1.0"),
        (("odom", "v"), True),
        (("sonar", "ranges"), 5.0),
        (("sonar", "ranges", 1), None),
        (("fiducials", "detections"), {"kind": "robot"}),
        (("fiducials", "detections", 0), "station_R"),
        (("fiducials", "detections", 0, "kind"), 1),
        (("fiducials", "detections", 0, "id"), 1.0),
        (("power", "resources", 0), 0),
        (("power", "refilling", 1), 0),
        (("task", "in_area"), 1),
        (("deaths",), "0"),
    ],
)
def test_reject_wrong_types_in_a_sense_frame(path, value):
    obj = unpack(SAMPLES["sense"])
    set_field(SenseFrame, obj, path, value)
    rejects(SenseFrame, obj, "expected")


@pytest.mark.parametrize(
    ("name", "value"),
    [("levels", ["0.5", 0.5]), ("levels", [True, 0.5]), ("refilling", [1, 0])],
)
def test_reject_wrong_item_types(name, value):
    obj = unpack(POWER)
    obj[name] = value
    rejects(Power, obj, "expected")


def test_reject_long_string():
    obj = unpack(SAMPLES["robot_event"])
    obj["event"] = "x" * 300
    rejects(RobotEvent, obj, "longer than 256")


@pytest.mark.parametrize("levels", [[1.5, 0.5], [0.5, -0.01], [1.0000001, 1.0]])
def test_reject_power_levels_outside_unit_interval(levels):
    obj = unpack(POWER)
    obj["levels"] = levels
    rejects(Power, obj, r"level outside \[0, 1\]")
    nested = unpack(SAMPLES["sense"])
    set_field(SenseFrame, nested, ("power", "levels"), levels)
    rejects(SenseFrame, nested, r"level outside \[0, 1\]")


def test_power_levels_at_the_bounds_are_fine():
    msg = Power(0.0, ("R", "B"), (0.0, 1.0), (False, False))
    assert decode(Power, msg.encode()) == msg


@pytest.mark.parametrize("levels", [[1.5, 0.5], [0.5, -0.01]])
def test_reject_robot_status_levels_outside_unit_interval(levels):
    # RobotStatus carries the same levels as Power and must validate them the same way
    obj = unpack(SAMPLES["robot_status"])
    obj["levels"] = levels
    rejects(RobotStatus, obj)


def test_reject_power_length_mismatch():
    obj = unpack(POWER)
    obj["refilling"] = [True]
    rejects(Power, obj, "one level and one refilling flag")


def test_reject_power_with_one_resource():
    obj = unpack(POWER)
    obj["resources"], obj["levels"], obj["refilling"] = ["R"], [0.5], [False]
    rejects(Power, obj, "one level and one refilling flag")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("thresholds", [0.5]),
        ("thresholds", [0.5, 1.5]),
        ("q", [0.0] * 26),
        ("state", 9),
        ("state", -1),
        ("updates", -1),
    ],
)
def test_reject_telemetry_of_the_wrong_shape(field, value):
    obj = unpack(SAMPLES["telemetry"])
    obj[field] = value
    rejects(Telemetry, obj, "telemetry")


def test_reject_robot_status_with_too_few_levels():
    obj = unpack(SAMPLES["robot_status"])
    obj["levels"] = []
    rejects(RobotStatus, obj, "number of levels")


def test_reject_a_status_batch_whose_robots_and_statuses_differ():
    obj = unpack(SAMPLES["status_batch"])
    obj["robots"] = ["r0"]
    rejects(StatusBatch, obj, "robots and statuses differ")
    obj = unpack(SAMPLES["status_batch"])
    obj["statuses"] = [1.0, 2.0]
    rejects(StatusBatch, obj)


@pytest.mark.parametrize("ranges", [[-0.1], [1.0, -1e-9, 2.0]])
def test_reject_negative_sonar_range(ranges):
    obj = unpack(SONAR)
    obj["ranges"] = ranges
    rejects(SonarScan, obj, "negative range")
    nested = unpack(SAMPLES["sense"])
    set_field(SenseFrame, nested, ("sonar", "ranges"), ranges)
    rejects(SenseFrame, nested, "negative range")


def test_reject_negative_fiducial_range():
    obj = unpack(FIDS)
    obj["detections"][0]["range"] = -1.0
    rejects(Fiducials, obj, "negative range")
    nested = unpack(SAMPLES["sense"])
    set_field(SenseFrame, nested, ("fiducials", "detections", 1, "range"), -1.0)
    rejects(SenseFrame, nested, "negative range")


@pytest.mark.parametrize("state", ["paused", "", "RUNNING"])
def test_reject_unknown_world_state(state):
    obj = unpack(SAMPLES["world_state"])
    obj["state"] = state
    rejects(WorldState, obj, "unknown world state")


def test_world_state_ended_is_fine():
    obj = unpack(SAMPLES["world_state"])
    obj["state"] = "ended"
    assert decode(WorldState, pack(obj)).state == "ended"


def test_reject_unknown_robot_event():
    obj = unpack(SAMPLES["robot_event"])
    obj["event"] = "born"
    rejects(RobotEvent, obj, "unknown robot event")


def test_decode_accepts_bytearray_and_memoryview():
    data = SAMPLES["cmd_vel"].encode()
    assert decode(VelocityCommand, bytearray(data)) == SAMPLES["cmd_vel"]
    assert decode(VelocityCommand, memoryview(data)) == SAMPLES["cmd_vel"]


def test_reject_binary_payloads_in_fields():
    obj = unpack(SAMPLES["robot_event"])
    obj["event"] = b"death"
    with pytest.raises(MessageError):
        decode(RobotEvent, pack(obj))


# ---- config ------------------------------------------------------------------------------


PAPER = load_config("paper")


def test_paper_world_defaults():
    w = PAPER.world
    assert (w.width, w.height) == (8.0, 6.0)
    assert w.robots == 3
    assert w.names() == ("r0", "r1", "r2")
    assert w.dt == 0.1
    assert w.stations == (
        Station("R", 0.0, 6.0, 0.5, 0.10),
        Station("R", 0.0, 0.0, 0.5, 0.10),
        Station("B", 8.0, 3.0, 0.5, 0.10),
    )
    ta = w.task_area
    assert (ta.x, ta.y, ta.radius, ta.points_per_s) == (0.0, 3.0, 0.75, 1.0)
    r = w.robot
    assert (r.length, r.width, r.mass) == (0.44, 0.38, 23.0)
    assert r.max_v == 0.5 and r.max_w == pytest.approx(math.radians(90))
    assert r.sonar_angles_deg == (-90.0, -50.0, -30.0, -10.0, 10.0, 30.0, 50.0, 90.0)
    assert (r.sonar_min, r.sonar_max, r.sonar_cone_deg) == (0.0, 5.0, 15.0)
    assert r.fiducial_range == 8.0 and r.fiducial_fov_deg == 360.0
    assert (w.resources.consumption_min, w.resources.consumption_max) == (0.010, 0.020)
    assert w.resources.initial_level == 1.0
    lc = PAPER.learning
    assert lc.gamma == 0.1
    assert lc.epsilon0 == 0.3
    assert lc.epsilon_decay == 0.999
    assert lc.full_level == 0.95
    assert lc.action_timeout_s == 60.0
    assert (lc.reward_work, lc.reward_below, lc.reward_refuel) == (0.01, 0.01, 5.0)
    assert (lc.threshold_min, lc.threshold_max) == (0.1, 0.9)
    ex = PAPER.exchange
    assert ex.period_s == 30.0
    assert ex.radius == 1.5
    assert ex.beta == 0.2
    assert (ex.sigma2_scale, ex.sigma2_decay) == (0.2, 100.0)


def test_paper_file_matches_builtin_defaults():
    assert SwarmConfig().validate() == PAPER


def write(tmp_path, text: str):
    path = tmp_path / "world.toml"
    path.write_text(text)
    return path


def test_partial_file_keeps_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "[learning]\ngamma = 0.2\n"))
    assert cfg.learning.gamma == 0.2
    assert cfg.learning.full_level == 0.95
    assert cfg.world == SwarmConfig().world
    cfg = load_config(write(tmp_path, "[world]\nwidth = 10\n"))  # an integer is a number
    assert cfg.world.width == 10.0 and type(cfg.world.width) is float


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[world]\nspeed = 3\n", "world.speed"),
        ("[world.robot]\nmax_speed = 1.0\n", "world.robot.max_speed"),
        ("[learning]\nalpha = 0.5\n", "learning.alpha"),
        ("[bogus]\nx = 1\n", "bogus"),
        (
            '[[world.stations]]\nresource = "R"\nx = 0.0\ny = 0.0\ncolour = "red"\n',
            r"world.stations\[0\].colour",
        ),
    ],
)
def test_unknown_key_raises(tmp_path, text, field):
    with pytest.raises(ConfigError, match=f"unknown key {field}"):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[world]\nrobots = "3"\n', "world.robots"),
        ("[world]\nrobots = 3.0\n", "world.robots"),
        ("[world]\nrobots = true\n", "world.robots"),
        ('[learning]\ngamma = "0.1"\n', "learning.gamma"),
        ("[learning]\ngamma = true\n", "learning.gamma"),
        ('[world.robot]\nsonar_rear = "no"\n', "world.robot.sonar_rear"),
        ("[world]\nname = 3\n", "world.name"),
        ("[world]\nstations = 5\n", "world.stations"),
        ("[world]\ntask_area = 1\n", "world.task_area"),
        ('[world.robot]\nsonar_angles_deg = [1.0, "a"]\n', r"world.robot.sonar_angles_deg\[1\]"),
        ("[world]\nspawn_points = [[1.0, 2.0, 3.0]]\n", r"world.spawn_points\[0\]"),
        ('[[world.stations]]\nresource = "R"\nx = "0"\ny = 0.0\n', r"world.stations\[0\].x"),
    ],
)
def test_wrong_type_raises(tmp_path, text, field):
    with pytest.raises(ConfigError, match=field):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[learning]\ngamma = nan\n", "learning.gamma"),
        ("[world]\nwidth = inf\n", "world.width"),
        ("[world.robot]\nmax_v = -inf\n", "world.robot.max_v"),
        ("[exchange]\nradius = nan\n", "exchange.radius"),
    ],
)
def test_non_finite_raises(tmp_path, text, field):
    with pytest.raises(ConfigError, match=f"{field}: must be finite"):
        load_config(write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[learning]\ngamma = 1.5\n", "learning.gamma"),
        ("[learning]\nfull_level = 0.0\n", "learning.full_level"),
        ("[learning]\nepsilon0 = 1.2\n", "learning.epsilon0"),
        ("[learning]\nepsilon_decay = 0.0\n", "learning.epsilon_decay"),
        ("[learning]\naction_timeout_s = 0.0\n", "learning.action_timeout_s"),
        ("[learning]\nthreshold_min = 0.8\nthreshold_max = 0.2\n", "threshold_min"),
        ("[world]\ndt = 0.3\n", "world.dt"),
        ("[world]\ndt = 0.0\n", "world.dt"),
        ("[world]\ndt = -0.1\n", "world.dt"),
        ("[world]\nrobots = -1\n", "world.robots"),
        ("[world]\nwidth = 0.5\n", "world.width"),
        ('[world]\nrobot_names = ["a", "a"]\n', "world.robot_names"),
        ('[world]\nrobot_names = ["a/b"]\n', "robot name"),
        ("[world.robot]\nmax_v = 0.0\n", "robot speed limits"),
        ("[world.robot]\nwatchdog_s = 0.0\n", "robot.watchdog_s"),
        ("[world.robot]\nsonar_max = 0.0\n", "robot.sonar_min < robot.sonar_max"),
        ("[world.resources]\nconsumption_min = 0.5\n", "consumption_min"),
        ("[world.resources]\ninitial_level = 1.5\n", "resources.initial_level"),
        ("[exchange]\nbeta = 0.0\n", "exchange.beta"),
        ("[exchange]\nperiod_s = -1.0\n", "exchange.period_s"),
        ('[[world.stations]]\nresource = "G"\nx = 0.0\ny = 0.0\n', "station resource 'G'"),
        (
            '[[world.stations]]\nresource = "R"\nx = 0.0\ny = 0.0\n'
            '[[world.stations]]\nresource = "B"\nx = 9.0\ny = 3.0\n',
            "outside the arena",
        ),
        ('[[world.stations]]\nresource = "R"\nx = 0.0\ny = 0.0\n', "no station for resource B"),
        ("[world]\nspawn_points = [[9.0, 1.0]]\n", "spawn point"),
        (
            '[[world.stations]]\nresource = "R"\nx = 0.0\ny = 0.0\nrate = -0.1\n'
            '[[world.stations]]\nresource = "B"\nx = 8.0\ny = 3.0\n',
            "its rate must be > 0",
        ),
        ("[world.robot]\nlength = -0.44\n", "robot.length"),
        ("[world.robot]\nmass = 0.0\n", "robot.mass"),
        ("[world.robot]\nsonar_cone_deg = 0.0\n", "robot.sonar_cone_deg"),
        ("[world.robot]\nfiducial_range = 0.0\n", "robot.fiducial_range"),
        ("[world.robot]\nfiducial_fov_deg = 400.0\n", "robot.fiducial_fov_deg"),
        ("[world]\nspawn_margin = -1.0\n", "world.spawn_margin"),
        ("[world.task_area]\nradius = 0.0\n", "world.task_area.radius"),
        ("[world.task_area]\nx = -1.0\n", "world.task_area must be in the arena"),
        ("[world.task_area]\npoints_per_s = -1.0\n", "world.task_area.points_per_s"),
    ],
)
def test_bad_value_raises(tmp_path, text, field):
    with pytest.raises(ConfigError, match=field):
        load_config(write(tmp_path, text))


def test_station_without_position_raises(tmp_path):
    with pytest.raises(ConfigError, match="world.stations"):
        load_config(write(tmp_path, '[[world.stations]]\nresource = "R"\n'))


def test_not_toml_raises(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[world\nwidth = = 3\n"))


def test_missing_file_raises(tmp_path):
    with pytest.raises(ConfigError, match="no world file"):
        load_config(tmp_path / "nowhere.toml")
    with pytest.raises(ConfigError, match="no world file"):
        load_config("no-such-world")


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize("n", [0, 1, 2, 5, 12])
def test_with_robots_names(n):
    cfg = with_robots(PAPER, n)
    assert cfg.world.robots == n
    assert cfg.world.names() == tuple(f"r{i}" for i in range(n))
    assert load_config("paper", robots=n).world.names() == cfg.world.names()
    # nothing else changes
    assert cfg.learning == PAPER.learning
    assert cfg.world.stations == PAPER.world.stations


def test_with_robots_keeps_given_names(tmp_path):
    cfg = load_config(write(tmp_path, '[world]\nrobots = 2\nrobot_names = ["ann", "bob"]\n'))
    assert cfg.world.names() == ("ann", "bob")
    assert with_robots(cfg, 4).world.names() == ("ann", "bob", "r2", "r3")
    assert with_robots(cfg, 1).world.names() == ("ann",)
    assert with_robots(cfg, 2).world.names() == ("ann", "bob")


def test_with_robots_validates():
    with pytest.raises(ConfigError, match="world.robots"):
        with_robots(PAPER, -1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("thresholds", [0.5]),
        ("thresholds", [0.5, 1.01]),
        ("thresholds", [-0.1, 0.5]),
        ("expert", -1.0),
        ("expert", 1e12),
        ("expert", float("nan")),
        ("expert", float("inf")),
        ("thresholds", [0.5, "x"]),
        ("tick", 1.5),
    ],
)
def test_reject_bad_exchange_answers(field, value):
    obj = unpack(SAMPLES["exchange_answer"])
    obj[field] = value
    rejects(ExchangeAnswer, obj)


def test_reject_exchange_query_of_unknown_scope():
    obj = unpack(SAMPLES["exchange_query"])
    obj["scope"] = "everyone"
    rejects(ExchangeQuery, obj, "scope")


def test_batches_refuse_arrays_of_different_lengths_and_bad_actuators():
    with pytest.raises(MessageError, match="differ"):
        decode(CommandBatch, CommandBatch(1, ("r0", "r1"), (0.1,), (0.0, 0.0), (-1, -1)).encode())
    with pytest.raises(MessageError, match="task is -1, 0 or 1"):
        decode(CommandBatch, CommandBatch(1, ("r0",), (0.1,), (0.0,), (7,)).encode())
    with pytest.raises(MessageError, match="robots and frames differ"):
        decode(SenseBatch, SenseBatch(1, 0.1, ("r0", "r1"), (b"x",)).encode())


def test_only_a_batch_may_carry_bytes_and_not_too_many():
    frame = SAMPLES["sense"].encode()
    assert decode(SenseBatch, SenseBatch(1, 0.1, ("r0",), (frame,)).encode()).frames == (frame,)
    with pytest.raises(MessageError):
        decode(SenseBatch, SenseBatch(1, 0.1, ("r0",), (b"x" * (1 << 17),)).encode())
    with pytest.raises(MessageError, match="max_bin_len"):
        decode(Clock, pack({"_v": SCHEMA_VERSION, "_t": "clock", "tick": b"1", "time": 0.0}))


def test_the_monitor_keeps_the_good_statuses_of_a_batch_and_counts_the_bad_one(tmp_path):
    from swarm.config import load_config
    from swarm.run import RunOptions, SwarmRun

    run = SwarmRun(load_config("paper"), RunOptions(out=tmp_path, progress=False))
    good = RobotStatus(1.0, True, 1.0, 0.0, 0, 0.0, 1.0, 2.0, 0.1, (0.5, 0.6), True)
    bad = msgpack.packb({"_v": SCHEMA_VERSION, "_t": "robot_status", "time": float("nan")})
    batch = StatusBatch(10, 1.0, ("r0", "r1", "ghost"), (good.encode(), bad, good.encode()))
    run._handle(Inbound("status_batch", "swarm/run/batch/status", batch.encode(), True))
    assert run.metrics.robots["r0"].final_status == good
    assert run.metrics.robots["r1"].final_status is None
    assert run.drops.as_dict() == {"invalid": 1, "unknown robot": 1}


def test_the_monitor_takes_the_statuses_a_batch_carries_in_process(tmp_path):
    from swarm.carried import DecodedStatusBatch
    from swarm.config import load_config
    from swarm.run import RunOptions, SwarmRun

    run = SwarmRun(load_config("paper"), RunOptions(out=tmp_path, progress=False))
    good = RobotStatus(1.0, True, 1.0, 0.0, 0, 0.0, 1.0, 2.0, 0.1, (0.5, 0.6), True)
    robots = ("r0", "ghost")
    batch = StatusBatch(10, 1.0, robots, (good.encode(), good.encode()))
    carried = DecodedStatusBatch(10, 1.0, robots, (good, good))
    key = "swarm/run/batch/status"
    run._handle(Inbound("status_batch", key, batch.encode(), True, carried))
    assert run.metrics.robots["r0"].final_status is good  # the carried object itself
    assert run.drops.as_dict() == {"unknown robot": 1}


def test_the_monitor_takes_the_telemetry_a_sample_carries_in_process(tmp_path):
    from swarm.config import load_config
    from swarm.run import RunOptions, SwarmRun

    run = SwarmRun(load_config("paper"), RunOptions(out=tmp_path, progress=False))
    sent = decode(Telemetry, SAMPLES["telemetry"].encode())
    key = run.keys.robot("r1").telemetry
    run._handle(Inbound("telemetry", key, sent.encode(), True, sent))
    assert run.metrics.robots["r1"].final_telemetry is sent
    run._handle(Inbound("telemetry", key, sent.encode(), True, None))  # the bytes, decoded
    assert run.metrics.robots["r1"].final_telemetry == sent
    assert run.metrics.robots["r1"].final_telemetry is not sent


def test_a_scaled_world_keeps_the_paper_density(tmp_path, monkeypatch):
    paper = load_config("paper")
    big = load_config("paper-x300")
    assert big.world.name == "paper-x300" and big.world.names()[-1] == "r299"
    area = lambda w: w.width * w.height  # noqa: E731
    assert area(big.world) / 300 == pytest.approx(area(paper.world) / 3)
    # The places grow with the arena; the sizes, the robot and the rest stay.
    assert [(s.x / big.world.width, s.y / big.world.height) for s in big.world.stations] == [
        (s.x / 8.0, s.y / 6.0) for s in paper.world.stations
    ]
    assert [s.radius for s in big.world.stations] == [s.radius for s in paper.world.stations]
    assert big.world.task_area.radius == paper.world.task_area.radius
    assert big.world.robot == paper.world.robot and big.learning == paper.learning
    renamed = dataclasses.replace(paper.world, name="paper-x3")
    assert load_config("paper-x3") == dataclasses.replace(paper, world=renamed)
    assert load_config("paper-x300", robots=10).world.robots == 10  # --robots still rules
    # The numbers the benchmark's world files held before these worlds were built in.
    s = math.sqrt(30 / 3)
    x30 = load_config("paper-x30").world
    assert (x30.width, x30.height) == (8.0 * s, 6.0 * s)
    assert [(st.resource, st.x, st.y) for st in x30.stations] == [
        ("R", 0.0, 6.0 * s),
        ("R", 0.0, 0.0),
        ("B", 8.0 * s, 3.0 * s),
    ]
    assert (x30.task_area.x, x30.task_area.y) == (0.0, 3.0 * s)
    # A file of that name is a file, not the scaled world.
    (tmp_path / "paper-x5").write_text('[world]\nname = "mine"\n')
    monkeypatch.chdir(tmp_path)
    assert load_config("paper-x5").world.name == "mine"
    for bad in ("paper-x0", "paper-x05", "mars-x10"):
        with pytest.raises(ConfigError):
            load_config(bad)
