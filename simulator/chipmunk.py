"""Chipmunk's C functions, as compiled kernels call them: one kernel can then run a whole
step (the batch reads and writes of the bodies, the traction changes, the substeps)
instead of a dozen Python calls into pymunk, each with its own overhead.

The functions are the ones pymunk itself calls, found by name in pymunk's own cffi
library (``pymunk._chipmunk``): ``cpSpaceStep``, ``cpSpaceEachBody`` with pymunk's batch
iterators, and ``cpConstraintSetMaxForce``. The kernels get their addresses as integers
(so numba's on-disk cache stays valid from one process to the next); the structures the
batch iterators fill are laid out by cffi from pymunk's own declarations, and read by
their fields' offsets, never by a layout written here.

:func:`native_space` gives ``None`` where pymunk does not have what this needs: the
engine then steps through pymunk's Python API, with the same numbers
(tests/test_unit_chipmunk.py holds the two to the bit).
"""

from __future__ import annotations

import logging
from typing import Any, NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

log = logging.getLogger(__name__)

# The order of :class:`NativeSpace.functions`.
EACH_BODY, SPACE_STEP, SET_MAX_FORCE, GET_ITERATOR, SET_ITERATOR = range(5)
_SYMBOLS = (
    "cpSpaceEachBody",
    "cpSpaceStep",
    "cpConstraintSetMaxForce",
    "pmSpaceBodyGetIteratorFuncBatched",
    "pmSpaceBodySetIteratorFuncBatched",
)


@intrinsic
def each_body(typingctx: Any, function: Any, space: Any, iterator: Any, data: Any) -> Any:
    """``cpSpaceEachBody(space, iterator, data)``, every argument an address."""
    sig = types.void(types.int64, types.int64, types.int64, types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, pointer, pointer])
        call = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(call, [builder.inttoptr(a, pointer) for a in args[1:]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def with_double(typingctx: Any, function: Any, target: Any, value: Any) -> Any:
    """``function(target, value)`` for a C function of a pointer and a double:
    ``cpSpaceStep(space, dt)``, ``cpConstraintSetMaxForce(constraint, force)``."""
    sig = types.void(types.int64, types.int64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.VoidType(), [pointer, ir.DoubleType()])
        call = builder.inttoptr(args[0], kind.as_pointer())
        builder.call(call, [builder.inttoptr(args[1], pointer), args[2]])
        return context.get_dummy_value()

    return sig, codegen


class NativeSpace(NamedTuple):
    """What a kernel needs to step a pymunk space itself.

    ``tables[k]`` is the address of the batch data of pass k: the reads first, then the
    write. ``rows[k]`` are the rows pass k reads or writes, one per body in the space's
    order, and ``headers[k]`` the (count, capacity) of its float array, which a pass
    advances: a kernel sets the count to 0 before each pass and, after a read, checks that
    it is one row per body and that the capacity did not change (the array was not moved).
    ``keep`` holds the cffi objects alive."""

    functions: np.ndarray  # int64 addresses, in the order of EACH_BODY ...
    space: int
    tables: np.ndarray  # int64 addresses of pmBatchedData
    rows: tuple[np.ndarray, ...]
    headers: tuple[np.ndarray, ...]  # int32 views of the pmFloatArray structures
    keep: tuple


SLACK = 8  # spare elements of a read array: chipmunk grows one before it is quite full


def native_space(
    space: Any, bodies: int, reads: list[tuple[Any, int]], write: tuple[Any, np.ndarray]
) -> NativeSpace | None:
    """The native handles to read ``reads`` ((fields, width) each) of every one of the
    ``bodies`` bodies of ``space``, and to write the fields of ``write`` from its float64
    C-contiguous (bodies, width) array; None if this pymunk lacks a function or a
    structure this relies on.

    A read fills an array that chipmunk allocated, with room to spare, so that it never
    has to grow it (growing reallocates); the written array is read in place, as
    ``pymunk.batch.Buffer.set_float_buf`` does."""
    fields, buffer = write
    if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or len(buffer) != bodies:
        raise ValueError("the written rows must be a C-contiguous float64 row per body")
    if getattr(space, "threaded", False):
        return None  # pymunk steps a threaded space with another function
    from pymunk._chipmunk import ffi, lib

    try:
        functions = np.array(
            [int(ffi.cast("uintptr_t", ffi.addressof(lib, name))) for name in _SYMBOLS],
            dtype=np.int64,
        )
        layout = dict(ffi.typeof("pmFloatArray").fields)
        if (
            ffi.sizeof("cpFloat") != 8
            or layout["num"].type.cname != "int"
            or layout["max"].type.cname != "int"
            or (layout["num"].offset, layout["max"].offset) != (0, 4)
        ):
            raise TypeError("pmFloatArray is not (int num, int max, double *arr)")
        no_ints = ffi.new("pmIntArray *")
        arrays, rows = [], []
        for _, width in reads:
            capacity = bodies * width + SLACK
            arrays.append(ffi.gc(lib.pmFloatArrayNew(capacity), lib.pmFloatArrayFree))
            memory = ffi.buffer(arrays[-1].arr, 8 * capacity)
            rows.append(np.frombuffer(memory, dtype=np.float64)[: bodies * width])
            rows[-1] = rows[-1].reshape(bodies, width)
        written = ffi.new("pmFloatArray *")
        pin = ffi.from_buffer("double[]", buffer)
        written.arr, written.max, written.num = pin, buffer.size, buffer.size
        arrays.append(written)
        rows.append(buffer)
        tables = [ffi.new("pmBatchedData *") for _ in arrays]
        for table, array, (field, _) in zip(tables, arrays, [*reads, write]):
            table.fields = field.value
            table.floatArray = array
            table.intArray = no_ints
        headers = tuple(np.frombuffer(ffi.buffer(a, 8), dtype=np.int32) for a in arrays)
    except (AttributeError, KeyError, TypeError, ffi.error) as exc:
        log.warning("pymunk's C functions are not reachable (%s): stepping in Python", exc)
        return None
    return NativeSpace(
        functions=functions,
        space=int(ffi.cast("uintptr_t", space._space)),
        tables=np.array([int(ffi.cast("uintptr_t", t)) for t in tables], dtype=np.int64),
        rows=tuple(rows),
        headers=headers,
        keep=(space, no_ints, arrays, pin, tables),
    )


def address_of(handle: Any) -> int:
    """The address behind a pymunk object's cffi handle (a constraint's ``_constraint``)."""
    from pymunk._chipmunk import ffi

    return int(ffi.cast("uintptr_t", handle))
