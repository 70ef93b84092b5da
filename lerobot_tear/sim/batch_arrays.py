"""One MjData array of every environment of a batch, read and written in one compiled call.

A batched twin keeps one `MjData` per environment, and each of its arrays (qpos, qvel, qfrc_bias, ctrl, ...)
is a separate allocation, so gathering the six servo joints of 16 arms from Python is 16 indexings of ~0.5 µs
each, every servo update. MuJoCo allocates these arrays once per `MjData` (`mj_makeData`) and never moves
them, so their addresses are fixed for the `MjData`'s lifetime: `BatchArray` keeps the NumPy views (which keep
their `MjData` alive) and their addresses, and a numba function copies the chosen elements of every
environment in one call. Only plain copies: the numbers are the ones Python indexing would give, to the bit.

Arrays MuJoCo reallocates every step (the `efc_*` rows of the constraint solver, sized by the active
constraints) must not be read this way; read them from the `MjData` at the time.

The coupling's compiled functions inline `gather` and `scatter` from this file, which numba's cache does not
track (numba/numba#1833), so, as for the servo package, the sim package's cached machine code is dropped
whenever one of its sources changed (`drop_stale_caches`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from lerobot_tear.servo.kernel import drop_stale_caches, jit

drop_stale_caches(Path(__file__).parent)


@intrinsic
def float64_pointer(typingctx, address):
    """The float64 pointer at integer `address` (numba has no cast from an integer to a pointer)."""
    signature = types.CPointer(types.float64)(types.intp)

    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return signature, codegen


@intrinsic
def call_pointers(typingctx, function, first, second):
    """Call the C function `void f(void *, void *)` at integer address `function` with the pointers at `first` and
    `second` (e.g. `mj_step(model, data)`: compiled code stepping MuJoCo without a Python call per step)."""
    signature = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, sig, args):
        pointer = ir.IntType(8).as_pointer()
        callee = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [pointer, pointer]).as_pointer())
        builder.call(callee, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer)])
        return context.get_dummy_value()

    return signature, codegen


@jit
def gather(addresses: np.ndarray, size: int, index: np.ndarray, out: np.ndarray) -> None:
    """`out[e, j] = array_e[index[e, j]]` for the float64 arrays of `size` elements at `addresses[e]`."""
    for e in range(addresses.size):
        source = numba.carray(float64_pointer(addresses[e]), size)
        for j in range(index.shape[1]):
            out[e, j] = source[index[e, j]]


@jit
def scatter(addresses: np.ndarray, size: int, index: np.ndarray, values: np.ndarray) -> None:
    """`array_e[index[e, j]] = values[e, j]` for the float64 arrays of `size` elements at `addresses[e]`."""
    for e in range(addresses.size):
        target = numba.carray(float64_pointer(addresses[e]), size)
        for j in range(index.shape[1]):
            target[index[e, j]] = values[e, j]


class BatchArray:
    """The same MjData array (or any fixed float64 array) of every environment, e.g. each arm's `qpos`.

    Args:
        arrays: one C-contiguous float64 array per environment, all of one size, that never move (MjData arrays
            other than the per-step `efc_*` rows; model arrays). Held here, so their memory outlives this object.
    """

    def __init__(self, arrays: Sequence[np.ndarray]) -> None:
        arrays = list(arrays)
        sizes = {a.size for a in arrays}
        if not arrays or len(sizes) != 1:
            raise ValueError(f"one array per environment, all of one size; got sizes {sorted(sizes)}")
        for a in arrays:
            if a.dtype != np.float64 or not a.flags.c_contiguous or not a.flags.writeable:
                raise ValueError(f"arrays must be writable C-contiguous float64, got {a.dtype} {a.flags}")
        self._arrays = arrays
        self.size = sizes.pop()
        self.addresses = np.array([a.ctypes.data for a in arrays], dtype=np.intp)

    def __len__(self) -> int:
        return len(self._arrays)

    def index(self, elements: Sequence[int] | np.ndarray) -> np.ndarray:
        """The index table `gather` and `scatter` take: the same `elements` of every environment, or one row of
        elements per environment ([n_envs, k]); checked against the arrays' size."""
        table = np.array(np.broadcast_to(np.asarray(elements, dtype=np.intp), (len(self), np.shape(elements)[-1])))
        if table.size and (table.min() < 0 or table.max() >= self.size):
            raise IndexError(f"elements {table.tolist()} outside arrays of {self.size}")
        return table

    def gather(self, index: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Copy `array_e[index[e, j]]` into `out[e, j]` ([n_envs, k], an index table from `index`) and return `out`."""
        gather(self.addresses, self.size, index, out)
        return out

    def scatter(self, index: np.ndarray, values: np.ndarray) -> None:
        """Store `values[e, j]` ([n_envs, k]) into `array_e[index[e, j]]`."""
        scatter(self.addresses, self.size, index, values)
