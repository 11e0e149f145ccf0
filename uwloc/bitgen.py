"""numpy Generators drawn from inside compiled code, to the bit; arrays read there by address.

The filter draws its particles' uniforms and the world draws its motion noise inside numba
kernels, one call for many envs, each env from its own ``numpy.random.Generator``: the kernels
call the generator's C ``next_double`` through the address of its ``bitgen_t``, so they draw
exactly what ``rng.random()`` would and leave the generator where it would. Below both rooms
(``uwloc.sim`` and ``uwloc.estimation`` use it; it imports neither).
"""

from __future__ import annotations

import ctypes
from typing import Any, ClassVar

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

_capsule_pointer = ctypes.pythonapi.PyCapsule_GetPointer
_capsule_pointer.restype = ctypes.c_void_p
_capsule_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]


def generator_address(rng: np.random.Generator) -> int:
    """The address of ``rng``'s ``bitgen_t`` (numpy's C interface to a bit generator, from its
    ``capsule``: the state and the ``next_double`` that draws from it), for compiled code.
    ``rng.random(n)`` is ``next_double(state)`` n times, so a kernel that calls it
    (:func:`next_double`) draws the same numbers and leaves ``rng`` where ``rng.random``
    would, without a Python call per generator. Valid while ``rng`` lives; 1.5 us a call
    (the ``ctypes`` interface costs 16)."""
    address = _capsule_pointer(rng.bit_generator.capsule, b"BitGenerator")
    assert address is not None
    return address


@intrinsic
def next_double(typingctx, bitgen):  # type: ignore[no-untyped-def]  # pragma: no cover
    """One uniform in [0, 1) from the generator at :func:`generator_address`: numpy's
    ``bitgen_t`` is ``{state, next_uint64, next_uint32, next_double, next_raw}``, five
    pointers; this calls ``next_double(state)``."""
    if not isinstance(bitgen, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        pointer = ir.IntType(8).as_pointer()
        call = ir.FunctionType(ir.DoubleType(), [pointer])
        struct = builder.inttoptr(args[0], ir.LiteralStructType([pointer] * 5).as_pointer())
        zero = ir.Constant(ir.IntType(32), 0)
        state = builder.load(builder.gep(struct, [zero, ir.Constant(ir.IntType(32), 0)]))
        fn = builder.load(builder.gep(struct, [zero, ir.Constant(ir.IntType(32), 3)]))
        return builder.call(builder.bitcast(fn, call.as_pointer()), [state])

    return types.float64(types.intp), codegen


def _pointer_intrinsic(element: types.Type, name: str):  # type: ignore[no-untyped-def]
    @intrinsic
    def pointer(typingctx, address):  # type: ignore[no-untyped-def]  # pragma: no cover
        if not isinstance(address, types.Integer):
            return None
        sig = types.CPointer(element)(address)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    pointer.__name__ = pointer.__qualname__ = name
    return pointer


# An array's address (``array.ctypes.data``) as a pointer that ``numba.carray`` makes a view
# of: kernels over many envs read each env's own map (collision field, reach table) this way,
# one call for envs on as many maps. Valid while the array lives.
float64_pointer = _pointer_intrinsic(types.float64, "float64_pointer")
int64_pointer = _pointer_intrinsic(types.int64, "int64_pointer")


def array_address(array: np.ndarray, dtype: type) -> tuple[int, int]:
    """(address, size) of a C-contiguous 1-D ``array`` of ``dtype``, for the pointers above."""
    if array.dtype != dtype or array.ndim != 1 or not array.flags.c_contiguous:
        raise ValueError(f"array_address: needs a contiguous 1-D {np.dtype(dtype)} array")
    return int(array.ctypes.data), int(array.size)


class ArrayAddresses:
    """Pickling and copying for objects that keep their own arrays' addresses for kernels
    (:func:`array_address`): an address belongs to this object's arrays in this process, so a
    copy or an unpickled object takes its own. :meth:`_addresses` gives each address
    attribute's value from the object's arrays; :meth:`_set_addresses` stores them."""

    def _addresses(self) -> dict[str, tuple[int, ...]]:
        raise NotImplementedError

    def _set_addresses(self) -> None:
        for name, value in self._addresses().items():
            object.__setattr__(self, name, value)  # frozen dataclasses too

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in self._addresses():
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._set_addresses()


class CompiledDraws:
    """Pickling and copying for objects that keep their generators' addresses (for their
    kernels) beside the generators: ``ADDRESSES`` maps each address attribute to its
    generator's. An address belongs to this object in this process, so a copy or an unpickled
    object takes its own generator's, and never draws from, or outlives, the original's."""

    ADDRESSES: ClassVar[dict[str, str]] = {}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for address in self.ADDRESSES:
            del state[address]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        for address, rng in self.ADDRESSES.items():
            setattr(self, address, generator_address(getattr(self, rng)))
