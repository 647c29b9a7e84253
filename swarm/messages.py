"""Message schemas of the robot key space and their msgpack encoding.

Every payload is a msgpack map ``{"_v": SCHEMA_VERSION, "_t": KIND, <fields>}``; nested
messages are plain maps of their fields. A positional kind (the sense frame, sent for every
robot at every step) goes as ``{"_v", "_t", "f": [<fields>]}`` instead, its fields and
those of its nested messages as arrays in declaration order. Units are SI, angles in
radians, frames follow REP 103 (x forward, y left, yaw counter-clockwise; world origin at
the arena's lower-left corner). :func:`decode` turns anything that is not a valid
message of the expected kind (bad msgpack, trailing bytes, wrong version, missing or extra
fields, wrong types, NaN or infinities, values out of range) into a
:class:`MessageError`; it never returns a half-valid message.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, fields
from typing import Any, ClassVar, TypeVar, get_args, get_origin, get_type_hints

import msgpack

from swarm.config import RESOURCE_TYPES

SCHEMA_VERSION = 2  # 2: sense frames in the positional layout

M = TypeVar("M", bound="Message")


class MessageError(ValueError):
    """A payload that does not decode or validate."""


# ---- field parsers ----------------------------------------------------------------------


def _float(value: Any, path: str) -> float:
    if type(value) is float:
        if value - value != 0.0:  # NaN or infinity, faster than math.isfinite
            raise MessageError(f"{path}: not a finite number")
        return value
    if type(value) is int:
        return float(value)
    raise MessageError(f"{path}: expected a number, got {type(value).__name__}")


def _int(value: Any, path: str) -> int:
    if type(value) is not int:
        raise MessageError(f"{path}: expected an integer, got {type(value).__name__}")
    return value


def _bool(value: Any, path: str) -> bool:
    if type(value) is not bool:
        raise MessageError(f"{path}: expected a boolean, got {type(value).__name__}")
    return value


def _str(value: Any, path: str) -> str:
    if type(value) is not str:
        raise MessageError(f"{path}: expected a string, got {type(value).__name__}")
    if len(value) > 256:
        raise MessageError(f"{path}: string longer than 256 characters")
    return value


MAX_BLOB = 1 << 16  # bytes of one nested encoded message (a batch's frames)


def _bytes(value: Any, path: str) -> bytes:
    if type(value) is not bytes:
        raise MessageError(f"{path}: expected bytes, got {type(value).__name__}")
    if len(value) > MAX_BLOB:
        raise MessageError(f"{path}: more than {MAX_BLOB} bytes")
    return value


def _map(value: Any, path: str) -> dict[str, Any]:
    if type(value) is not dict:
        raise MessageError(f"{path}: expected a map, got {type(value).__name__}")
    return value


_MAX_ITEMS = 4096

# A packer of each thread's own, kept: msgpack.packb makes one at every call, a third of
# a small message's encoding. A packer is not for two threads at once (its buffer).
_packers = threading.local()


def _packer() -> msgpack.Packer:
    """This thread's packer (one that an error left half-written resets itself)."""
    try:
        return _packers.packer
    except AttributeError:
        _packers.packer = msgpack.Packer(use_bin_type=True)
        return _packers.packer


def _check_array(value: Any, path: str) -> None:
    if type(value) is not list and type(value) is not tuple:
        raise MessageError(f"{path}: expected an array, got {type(value).__name__}")
    if len(value) > _MAX_ITEMS:
        raise MessageError(f"{path}: more than {_MAX_ITEMS} items")


def _parser(kind: Any) -> Any:
    """A function (value, path) -> parsed value for an annotated field type."""
    if kind is float:
        return _float
    if kind is int:
        return _int
    if kind is bool:
        return _bool
    if kind is str:
        return _str
    if kind is bytes:
        return _bytes
    if kind is dict or get_origin(kind) is dict:
        return _map
    if isinstance(kind, type) and issubclass(kind, Message):
        return lambda value, path: kind._from_map(value, path)
    if get_origin(kind) is tuple:
        item = _parser(get_args(kind)[0])

        def parse_tuple(value: Any, path: str) -> tuple[Any, ...]:
            _check_array(value, path)
            return tuple([item(v, path) for v in value])

        return parse_tuple
    raise TypeError(f"unsupported message field type {kind!r}")


def _floats(value: Any, path: str) -> tuple[float, ...]:
    _check_array(value, path)
    for v in value:
        if type(v) is not float or v - v != 0.0:
            return tuple(_float(x, path) for x in value)
    return tuple(value)


def _scalars(kind: type, parse: Any) -> Any:
    """A parser of an array of ``kind`` (bool, int or str): one pass of type checks, and
    the item parser, with its precise error, only where one fails."""

    def parse_scalars(value: Any, path: str) -> tuple[Any, ...]:
        _check_array(value, path)
        for v in value:
            if type(v) is not kind or (kind is str and len(v) > 256):
                return tuple(parse(x, path) for x in value)
        return tuple(value)

    return parse_scalars


_SCALAR_ARRAYS = {bool: _scalars(bool, _bool), int: _scalars(int, _int), str: _scalars(str, _str)}


def _messages(kind: Any, value: Any, path: str) -> tuple[Any, ...]:
    _check_array(value, path)
    return tuple([kind._from_map(v, path) for v in value])


def _records(kind: Any, value: Any, path: str) -> tuple[Any, ...]:
    """An array of nested messages in the positional layout (see :func:`_generate_parser`)."""
    _check_array(value, path)
    return tuple([kind._from_fields(v, path) for v in value])


def _arity(cls: Any, value: Any, path: str) -> None:
    """Say what is wrong with a positional record that is not an array of its fields."""
    names = ", ".join(f.name for f in fields(cls))
    expected = f"expected an array of the {len(fields(cls))} fields ({names})"
    if type(value) is not list and type(value) is not tuple:
        raise MessageError(f"{path}: {expected}, got {type(value).__name__}")
    raise MessageError(f"{path}: {expected}, got {len(value)} values")


_SCALARS = (float, int, bool, str)


def _scalar_check(var: str, kind: Any, where: str, indent: str) -> list[str]:
    """Source lines that check the scalar ``var`` inline and, on any doubt, hand it to
    the generic parser, which raises the precise MessageError."""
    if kind is float:
        test, fix = f"type({var}) is not float or {var} - {var} != 0.0", f"{var} = _float"
    elif kind is str:
        test, fix = f"type({var}) is not str or len({var}) > 256", "_str"
    else:
        test, fix = f"type({var}) is not {kind.__name__}", f"_{kind.__name__}"
    return [f"{indent}if {test}:", f"{indent}    {fix}({var}, {where})"]


def _inline_records(var: str, item: Any, where: str, env: dict[str, Any]) -> list[str]:
    """Source lines that parse ``var``, an array of positional records of ``item`` whose
    fields are all scalars, in one loop with no call per record."""
    record = [f.name for f in fields(item)]
    kinds = get_type_hints(item)
    env[f"_k_{var}"] = item
    unpack = ", ".join(f"r{k}" for k in range(len(record)))
    lines = [
        f"if type({var}) is not list or len({var}) > {_MAX_ITEMS}:",
        f"    _check_array({var}, {where})",
        f"items_{var} = []",
        f"for rec in {var}:",
        f"    if type(rec) is not list or len(rec) != {len(record)}:",
        f"        _arity(_k_{var}, rec, {where})",
        f"    {unpack}, = rec",
    ]
    for k, name in enumerate(record):
        lines += _scalar_check(f"r{k}", kinds[name], f"({where} + {'.' + name!r})", "    ")
    lines += [f"    one = _k_{var}({unpack})"]
    if item.VALID_WHEN:
        valid = item.VALID_WHEN.format(**{name: f"r{k}" for k, name in enumerate(record)})
        lines += [f"    if not ({valid}):", "        one.check()"]
    elif item.check is not Message.check:
        lines += ["    one.check()"]
    lines += [f"    items_{var}.append(one)", f"{var} = tuple(items_{var})"]
    return lines


def _inline_array(var: str, item: Any, where: str, env: dict[str, Any]) -> list[str]:
    """Source lines that parse ``var``, an array of scalars, in one loop of type checks;
    where one fails, the array parser raises the precise MessageError (or converts ints
    to floats)."""
    if item is float:
        env["_floats"] = _floats
        test, fix = "type(v) is not float or v - v != 0.0", "_floats"
    else:
        fix = f"_p_{var}"
        env[fix] = _SCALAR_ARRAYS[item]
        test = f"type(v) is not {item.__name__}"
        if item is str:
            test += " or len(v) > 256"
    return [
        f"if type({var}) is not list or len({var}) > {_MAX_ITEMS}:",
        f"    _check_array({var}, {where})",
        f"for v in {var}:",
        f"    if {test}:",
        f"        {var} = {fix}({var}, {where})",
        "        break",
        "else:",
        f"    {var} = tuple({var})",
    ]


def _scalar_only(kind: Any) -> bool:
    return all(get_type_hints(kind)[f.name] in _SCALARS for f in fields(kind))


def _positional_lines(var: str, cls: Any, path: str, env: dict[str, Any]) -> list[str]:
    """Source lines that turn ``var``, the array of ``cls``'s fields, into a ``cls``: every
    nested message, array and check inline, with no call but the constructors'."""
    names = [f.name for f in fields(cls)]
    hints = get_type_hints(cls)
    env[f"_k_{var}"] = cls
    parts = [f"{var}_{i}" for i in range(len(names))]
    lines = [
        f"if type({var}) is not list or len({var}) != {len(names)}:",
        f"    _arity(_k_{var}, {var}, {path})",
        f"{', '.join(parts)}, = {var}",
    ]
    for part, name in zip(parts, names):
        kind = hints[name]
        where = f"({path} + {'.' + name!r})"
        item = get_args(kind)[0] if get_origin(kind) is tuple else None
        if kind in _SCALARS:
            lines += _scalar_check(part, kind, where, "")
        elif item is float or item in _SCALAR_ARRAYS:
            lines += _inline_array(part, item, where, env)
        elif isinstance(item, type) and issubclass(item, Message) and _scalar_only(item):
            lines += _inline_records(part, item, where, env)
        elif isinstance(item, type) and issubclass(item, Message):
            env[f"_k_{part}"] = item
            lines += [f"{part} = _records(_k_{part}, {part}, {where})"]
        elif isinstance(kind, type) and issubclass(kind, Message):
            lines += _positional_lines(part, kind, where, env)
        else:
            env[f"_p_{part}"] = _parser(kind)
            lines += [f"{part} = _p_{part}({part}, {where})"]
    lines += [f"{var} = _k_{var}({', '.join(parts)})"]
    if cls.check is not Message.check:  # most kinds have no range checks: skip the call
        lines += [f"{var}.check()"]
    return lines


def _generate_parser(cls: Any, hints: dict[str, Any], positional: bool = False) -> Any:
    """Source for a per-class parser: field by field, inline type checks for scalars, so
    that decoding a sense frame stays cheap. Any doubt goes to the generic parsers, which
    raise the precise MessageError.

    The map layout (``positional=False``) gives ``_from_map(cls, obj, path)``: a map of
    the fields by name. The positional layout gives ``_from_fields(cls, arr, path)``: an
    array of the fields in declaration order, nested messages as arrays of theirs too,
    all parsed in one function (:func:`_positional_lines`).
    """
    env: dict[str, Any] = {
        "MessageError": MessageError,
        "_float": _float,
        "_int": _int,
        "_bool": _bool,
        "_str": _str,
        "_bytes": _bytes,
        "_floats": _floats,
        "_messages": _messages,
        "_records": _records,
        "_arity": _arity,
        "_check_array": _check_array,
    }
    if positional:
        body = _positional_lines("obj", cls, "path", env)
        source = "def _from_fields(cls, obj, path):\n"
        source += "".join(f"    {line}\n" for line in [*body, "return obj"])
        exec(source, env)  # noqa: S102 - built from field names only
        return env["_from_fields"]
    names = [f.name for f in fields(cls)]
    top = 2 if cls.KIND else 0
    lines = [
        "def _from_map(cls, obj, path=''):",
        "    if type(obj) is not dict:",
        "        cls._reject(obj, path)",
        "    try:",
        *[f"        a{i} = obj[{n!r}]" for i, n in enumerate(names)],
        "    except KeyError:",
        "        cls._reject(obj, path)",
        f"    if len(obj) != {len(names)} + ({top} if not path else 0):",
        "        cls._reject(obj, path)",
    ]
    for i, name in enumerate(names):
        kind = hints[name]
        where = f"(path + {'.' + name!r} if path else {cls.KIND + '.' + name!r})"
        item = get_args(kind)[0] if get_origin(kind) is tuple else None
        if kind in _SCALARS:
            lines += _scalar_check(f"a{i}", kind, where, "    ")
        elif item is float:
            lines += [f"    a{i} = _floats(a{i}, {where})"]
        elif item in _SCALAR_ARRAYS:
            env[f"_p{i}"] = _SCALAR_ARRAYS[item]
            lines += [f"    a{i} = _p{i}(a{i}, {where})"]
        elif isinstance(item, type) and issubclass(item, Message):
            env[f"_k{i}"] = item
            lines += [f"    a{i} = _messages(_k{i}, a{i}, {where})"]
        elif isinstance(kind, type) and issubclass(kind, Message):
            env[f"_k{i}"] = kind
            lines += [f"    a{i} = _k{i}._from_map(a{i}, {where})"]
        else:
            env[f"_p{i}"] = _parser(kind)
            lines += [f"    a{i} = _p{i}(a{i}, {where})"]
    args = ", ".join(f"a{i}" for i in range(len(names)))
    lines += [f"    msg = cls({args})"]
    if cls.check is not Message.check:  # most kinds have no range checks: skip the call
        lines += ["    msg.check()"]
    lines += ["    return msg"]
    exec("\n".join(lines) + "\n", env)  # noqa: S102 - built from field names only
    return env["_from_map"]


def _nested_map(value: Message) -> dict[str, Any]:
    return value._to_map()


def _wire(kind: Any) -> Any:
    """How a field goes on the wire: None for values msgpack packs as they are."""
    if isinstance(kind, type) and issubclass(kind, Message):
        return _nested_map
    if get_origin(kind) is tuple:
        item = get_args(kind)[0]
        if isinstance(item, type) and issubclass(item, Message):
            return lambda value: [m._to_map() for m in value]
    return None


class Message:
    """Base of every message: a frozen dataclass with a KIND and typed fields."""

    KIND: ClassVar[str] = ""
    MAX_BIN: ClassVar[int] = 0  # bin values are refused unless a kind carries blobs
    # The payload's fields as one array ``"f"`` in declaration order, nested messages as
    # arrays of theirs, instead of maps by name: for the kinds sent for every robot at
    # every tick, where map keys were most of the bytes and of the decoding time.
    POSITIONAL: ClassVar[bool] = False
    # What check() requires, as an expression over the fields ("{range} >= 0.0"), for
    # records of an array: the parser tests it inline and calls check() (which raises
    # the precise error) only when it fails.
    VALID_WHEN: ClassVar[str] = ""
    _fields: ClassVar[tuple[tuple[str, Any, Any], ...]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._fields = ()  # filled in by _finish once the dataclass exists

    @classmethod
    def _finish(cls) -> None:
        hints = get_type_hints(cls)
        cls._fields = tuple(
            (f.name, _parser(hints[f.name]), _wire(hints[f.name])) for f in fields(cls)
        )
        # A generated _to_map: a dict display is several times faster than a loop over
        # the fields, and sense frames are encoded for every robot at every step.
        env: dict[str, Any] = {}
        items = []
        for name, _, wire in cls._fields:
            if wire is None:
                items.append(f"{name!r}: self.{name}")
            else:
                env[f"_w_{name}"] = wire
                items.append(f"{name!r}: _w_{name}(self.{name})")
        source = "def _to_map(self):\n    return {" + ", ".join(items) + "}\n"
        exec(source, env)  # noqa: S102 - the source is built from field names only
        cls._to_map = env["_to_map"]  # type: ignore[method-assign]
        positional = _generate_parser(cls, hints, positional=True)
        cls._from_fields = classmethod(positional)  # type: ignore[assignment]
        cls._to_fields = _generate_fields(cls, hints)  # type: ignore[method-assign]
        if cls.POSITIONAL:
            assert cls.KIND, "a positional message is a payload of its own, never nested"
            cls._from_map = classmethod(_from_envelope)  # type: ignore[assignment]
        else:
            cls._from_map = classmethod(_generate_parser(cls, hints))  # type: ignore[assignment]

    def check(self) -> None:
        """Range checks beyond types; subclasses raise MessageError."""

    def _to_map(self) -> dict[str, Any]:  # replaced per class by _finish
        raise NotImplementedError

    @classmethod
    def _from_map(cls: type[M], obj: Any, path: str = "") -> M:  # replaced by _finish
        raise NotImplementedError

    def _to_fields(self) -> list[Any]:  # replaced per class by _finish
        raise NotImplementedError

    @classmethod
    def _from_fields(cls: type[M], obj: Any, path: str) -> M:  # replaced by _finish
        raise NotImplementedError

    @classmethod
    def _reject(cls, obj: Any, path: str) -> None:
        """Say exactly what is wrong with a map that the fast parser refused."""
        where = path or cls.KIND
        if type(obj) is not dict:
            raise MessageError(f"{where}: expected a map, got {type(obj).__name__}")
        names = [n for n, _, _ in cls._fields]
        for name in names:
            if name not in obj:
                raise MessageError(f"{where}: missing field {name!r}")
        known = set(names) | ({"_v", "_t"} if not path else set())
        extra = sorted(str(k) for k in obj if k not in known)
        raise MessageError(f"{where}: unknown field {extra[0] if extra else '?'!r}")

    def encode(self) -> bytes:
        if self.POSITIONAL:
            out = {"_v": SCHEMA_VERSION, "_t": self.KIND, "f": self._to_fields()}
        else:
            out = self._to_map()
            out["_v"] = SCHEMA_VERSION
            out["_t"] = self.KIND
        return _packer().pack(out)


def _generate_fields(cls: Any, hints: dict[str, Any]) -> Any:
    """A per-class ``_to_fields(self)``: the positional layout's array of the fields."""
    items = []
    for f in fields(cls):
        kind = hints[f.name]
        item = get_args(kind)[0] if get_origin(kind) is tuple else None
        if isinstance(kind, type) and issubclass(kind, Message):
            items.append(f"self.{f.name}._to_fields()")
        elif isinstance(item, type) and issubclass(item, Message):
            items.append(f"[m._to_fields() for m in self.{f.name}]")
        else:
            items.append(f"self.{f.name}")
    env: dict[str, Any] = {}
    source = "def _to_fields(self):\n    return [" + ", ".join(items) + "]\n"
    exec(source, env)  # noqa: S102 - the source is built from field names only
    return env["_to_fields"]


def _from_envelope(cls: Any, obj: Any, path: str = "") -> Any:
    """A positional payload: ``{"_v", "_t", "f": [fields]}`` (decode checked _v and _t)."""
    if type(obj) is not dict or "f" not in obj or len(obj) != 3:
        extra = sorted(str(k) for k in obj if k not in ("_v", "_t", "f"))
        what = f"unknown field {extra[0]!r}" if extra else 'missing field "f"'
        raise MessageError(f'{cls.KIND}: {what} (its fields go as one array "f")')
    return cls._from_fields(obj["f"], cls.KIND)


def message(cls: type[M]) -> type[M]:
    """Class decorator: a slotted dataclass registered as a message kind.

    Not frozen: a frozen dataclass's __init__ costs a setattr call per field, and
    messages are built for every robot at every step. Treat them as values all the same.
    """
    dc = dataclass(slots=True)(cls)
    dc._finish()
    if dc.KIND:
        MESSAGE_TYPES[dc.KIND] = dc
    return dc


MESSAGE_TYPES: dict[str, type[Message]] = {}


def decode(cls: type[M], data: bytes | bytearray | memoryview) -> M:
    """Decode and validate a payload of kind ``cls``; raise MessageError otherwise."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=cls.MAX_BIN)
    except Exception as exc:  # msgpack raises several unrelated types
        raise MessageError(f"not msgpack: {type(exc).__name__}: {exc}") from None
    if type(obj) is not dict:
        raise MessageError("payload is not a msgpack map")
    version = obj.get("_v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise MessageError(f"schema version {obj.get('_v')!r}, expected {SCHEMA_VERSION}")
    if obj.get("_t") != cls.KIND:
        raise MessageError(f"message kind {obj.get('_t')!r}, expected {cls.KIND!r}")
    return cls._from_map(obj)


def decode_any(data: bytes) -> Message:
    """Decode a payload of whatever registered kind it says it is."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=MAX_BLOB)
    except Exception as exc:
        raise MessageError(f"not msgpack: {type(exc).__name__}: {exc}") from None
    kind = obj.get("_t") if type(obj) is dict else None
    cls = MESSAGE_TYPES.get(kind) if type(kind) is str else None
    if cls is None:
        raise MessageError(f"unknown message kind {kind!r}")
    return decode(cls, data)


def _within_unit(values: tuple[float, ...]) -> bool:
    """All in [0, 1] (the parsers let no NaN through): min and max, not a generator."""
    return not values or (min(values) >= 0.0 and max(values) <= 1.0)


def _require(ok: bool, text: str) -> None:
    if not ok:
        raise MessageError(text)


# ---- the messages ----------------------------------------------------------------------


@message
class Clock(Message):
    KIND = "clock"
    tick: int
    time: float  # simulated s since the world started


@message
class WorldState(Message):
    """The world's life cycle: ``running`` when stepping starts, ``ended`` at the end."""

    KIND = "world_state"
    state: str
    tick: int
    time: float
    seed: int
    dt: float
    robots: tuple[str, ...]
    clock: str  # "lockstep" or "realtime"
    info: dict  # the world configuration, for recordings

    def check(self) -> None:
        _require(self.state in ("running", "ended"), f"unknown world state {self.state!r}")


@message
class Odometry(Message):
    """Pose in the world (odom) frame and body velocity, REP 103."""

    KIND = "odometry"
    time: float
    x: float  # m
    y: float  # m
    yaw: float  # rad, counter-clockwise from +x
    v: float  # m/s, forward
    w: float  # rad/s


@message
class SonarScan(Message):
    KIND = "sonar"
    time: float
    ranges: tuple[float, ...]  # m, one per sonar in geometry order; max range = no echo

    def check(self) -> None:
        _require(min(self.ranges, default=0.0) >= 0.0, "sonar: negative range")


@message
class SonarPose(Message):
    x: float  # m, on the body (base_link), x forward
    y: float  # m, y left
    yaw: float  # rad


@message
class SonarGeometry(Message):
    """Answer to the geometry query: each sonar's pose on the body (Player's request)."""

    KIND = "sonar_geometry"
    poses: tuple[SonarPose, ...]
    min_range: float
    max_range: float
    cone: float  # full opening angle, rad


@message
class Fiducial(Message):
    """A detection: a marker (``station_R``, ``station_B``, ``task``) or a ``robot``."""

    VALID_WHEN = "{range} >= 0.0"
    kind: str
    id: int  # the marker's fiducial id; -1 for robots (no identity)
    range: float  # m, from the robot's centre
    bearing: float  # rad, in the robot frame

    def check(self) -> None:
        if self.range < 0.0:
            raise MessageError("fiducial: negative range")


@message
class Fiducials(Message):
    KIND = "fiducials"
    time: float
    detections: tuple[Fiducial, ...]


@message
class Power(Message):
    """The level of each resource type in [0, 1], and whether it is being refilled."""

    KIND = "power"
    time: float
    resources: tuple[str, ...]
    levels: tuple[float, ...]
    refilling: tuple[bool, ...]

    def check(self) -> None:
        levels = self.levels
        if not len(levels) == len(self.resources) == len(self.refilling) == len(RESOURCE_TYPES):
            raise MessageError(_POWER_COUNTS)
        if min(levels) < 0.0 or max(levels) > 1.0:
            raise MessageError("power: level outside [0, 1]")


_POWER_COUNTS = f"power: expected one level and one refilling flag for each of {RESOURCE_TYPES}"


@message
class TaskState(Message):
    KIND = "task_state"
    time: float
    in_area: bool
    working: bool  # in the area with the actuator on: earning points
    points: float  # task points since the last restart


@message
class RobotStatus(Message):
    KIND = "robot_status"
    time: float
    alive: bool
    lifetime: float  # simulated s since the last restart
    task_points: float  # since the last restart
    deaths: int
    total_task_points: float  # since the world started
    x: float
    y: float
    yaw: float
    levels: tuple[float, ...]
    commanded: bool  # a command arrived within the watchdog period

    def check(self) -> None:
        _require(len(self.levels) == len(RESOURCE_TYPES), "robot_status: wrong number of levels")
        _require(_within_unit(self.levels), "robot_status: level outside [0, 1]")


@message
class RobotEvent(Message):
    KIND = "robot_event"
    time: float
    event: str  # "death" or "restart"
    deaths: int
    lifetime: float  # of the life that ended (death) or 0 (restart)
    task_points: float
    x: float
    y: float

    def check(self) -> None:
        _require(self.event in ("death", "restart"), f"unknown robot event {self.event!r}")


@message
class SenseFrame(Message):
    """All of one robot's sensors for one tick: what the agent answers in lockstep."""

    KIND = "sense"
    POSITIONAL = True
    tick: int
    time: float
    odom: Odometry
    sonar: SonarScan
    fiducials: Fiducials
    power: Power
    task: TaskState
    lifetime: float
    deaths: int


@message
class SimHealth(Message):
    """The simulator's count of dropped samples (bad input), by reason."""

    KIND = "sim_health"
    tick: int
    time: float
    dropped: int
    reasons: tuple[str, ...]
    counts: tuple[int, ...]

    def check(self) -> None:
        _require(len(self.reasons) == len(self.counts), "sim_health: reasons and counts differ")


@message
class StatusBatch(Message):
    """Every robot's status of one tick in one sample, for observers of the whole world
    (the monitor of ``swarm run``): one sample a simulated second, not one per robot.
    Each status is an encoded :class:`RobotStatus`, as on the robot's own key."""

    KIND = "status_batch"
    MAX_BIN = MAX_BLOB
    tick: int
    time: float
    robots: tuple[str, ...]
    statuses: tuple[bytes, ...]

    def check(self) -> None:
        _require(
            len(self.robots) == len(self.statuses),
            "status_batch: robots and statuses differ in length",
        )


@message
class SenseBatch(Message):
    """Every robot's sense frame of one tick in one sample, for agent hosts that drive
    several robots. Each frame is an encoded :class:`SenseFrame`, so that a host decodes
    only the frames of its own robots."""

    KIND = "sense_batch"
    MAX_BIN = MAX_BLOB
    tick: int
    time: float
    robots: tuple[str, ...]
    frames: tuple[bytes, ...]

    def check(self) -> None:
        _require(len(self.robots) == len(self.frames), "sense_batch: robots and frames differ")


_TASK_CODES = frozenset((-1, 0, 1))


@message
class CommandBatch(Message):
    """A host's answer to a sense batch: one velocity command per robot it drives, and
    the task actuator (-1: unchanged, 0: off, 1: on). One sample, so that a command and
    an actuator change cannot overtake each other."""

    KIND = "cmd_batch"
    tick: int  # the sense tick this answers; -1 outside lockstep
    robots: tuple[str, ...]
    v: tuple[float, ...]  # m/s
    w: tuple[float, ...]  # rad/s
    task: tuple[int, ...]

    def check(self) -> None:
        n = len(self.robots)
        _require(
            len(self.v) == n and len(self.w) == n and len(self.task) == n,
            "cmd_batch: robots, v, w and task differ in length",
        )
        _require(_TASK_CODES.issuperset(self.task), "cmd_batch: task is -1, 0 or 1")


@message
class VelocityCommand(Message):
    KIND = "cmd_vel"
    tick: int  # the sense tick this answers; -1 outside lockstep
    v: float  # m/s, clipped by the robot to its limits
    w: float  # rad/s


@message
class TaskCommand(Message):
    KIND = "cmd_task"
    tick: int
    on: bool


@message
class Telemetry(Message):
    """An agent's learning state, for recorders and plots."""

    KIND = "telemetry"
    tick: int
    time: float
    mode: str
    state: int  # 0..8, s_R * 3 + s_B
    action: str
    decision: bool  # this sample marks a decision (Q update and new action)
    reward: float  # reward of the update at this decision, else 0
    thresholds: tuple[float, ...]
    expert: float
    epsilon: float
    updates: int
    q: tuple[float, ...]  # the Q-table, row-major (9 states x 3 actions)
    exchanges: int  # knowledge exchanges so far that changed the thresholds
    final: bool  # the last sample before the agent exits
    dropped: int  # samples the agent's process dropped so far (bad input)

    def check(self) -> None:
        _require(0 <= self.state < 9, "telemetry: state outside 0..8")
        _require(len(self.thresholds) == len(RESOURCE_TYPES), "telemetry: wrong thresholds")
        _require(_within_unit(self.thresholds), "telemetry: threshold outside [0, 1]")
        _require(len(self.q) == 27, "telemetry: the Q-table has 9 x 3 values")
        _require(self.updates >= 0, "telemetry: negative update count")


MAX_EXPERT = 1e7  # an expert state beyond this (115 days of life) is absurd: dropped


def _check_offer(kind: str, thresholds: tuple[float, ...], expert: float) -> None:
    _require(len(thresholds) == len(RESOURCE_TYPES), f"{kind}: wrong number of thresholds")
    _require(_within_unit(thresholds), f"{kind}: threshold outside [0, 1]")
    _require(0.0 <= expert <= MAX_EXPERT, f"{kind}: expert state outside [0, {MAX_EXPERT:g}]")


@message
class ExchangeQuery(Message):
    """What an asker sends: its knowledge and, for the range gate, where it stands.

    It carries no name, no robot key and no address: agents cannot tell each other apart.
    """

    KIND = "exchange_query"
    tick: int  # the asker's tick: peers answer from their state as of this tick
    scope: str  # "range" (peers within the radius) or "all" (after a death: D = A)
    thresholds: tuple[float, ...]
    expert: float
    x: float  # m, world frame
    y: float

    def check(self) -> None:
        _require(self.scope in ("range", "all"), f"unknown exchange scope {self.scope!r}")
        _check_offer("exchange_query", self.thresholds, self.expert)


@message
class ExchangeAnswer(Message):
    """A peer's answer: its own knowledge, and nothing that identifies it."""

    KIND = "exchange_answer"
    tick: int  # the tick of the query it answers
    thresholds: tuple[float, ...]
    expert: float

    def check(self) -> None:
        _check_offer("exchange_answer", self.thresholds, self.expert)


@message
class ExchangeEvent(Message):
    """Telemetry of one fusion an agent made: as asker, as peer, or after its death."""

    KIND = "exchange_event"
    tick: int
    time: float
    role: str  # "asker", "peer" or "death"
    peers: int  # offers fused besides the agent's own
    before: tuple[float, ...]
    after: tuple[float, ...]
    weights: tuple[float, ...]  # the agent's own weight first
    dropped: int  # answers that did not validate

    def check(self) -> None:
        _require(self.role in ("asker", "peer", "death"), f"unknown role {self.role!r}")
