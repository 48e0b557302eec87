"""Streaming (non-temporal) stores for numba kernels that write large images.

The image stacks of a step (12.6 MB a player at B = 256, R = 128) are far larger than the
caches by the time they are written again, so an ordinary store first reads each cache
line from memory ("read for ownership") and then writes it back: twice the traffic. A
streaming store writes whole lines without reading them. Measured on this project's 2-core
machine, filling a cold 12.6 MB buffer took 1.19 ms with ordinary 8-byte stores and 0.46 ms
with streaming ones (the speed of ``memset``); rendering one player's images took 0.31 ms
with 8-byte streaming stores of looked-up pixel words and 0.22 ms with the 64-byte stores
of :func:`store_bits_as_pixels`.

Streaming stores are weakly ordered: a kernel ends its writes with :func:`store_fence`
before other threads may read them. On CPUs without them LLVM emits ordinary stores.
"""

from __future__ import annotations

import platform

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def store_bits_as_pixels(typingctx, array, index, word):
    """Write the 64 bits of ``word`` as 64 bytes {0, 1} (bit k -> byte k) to
    ``array[index:index + 64]`` with one streaming 64-byte store.

    ``array``: 1-d, C-contiguous uint8; ``array.ctypes.data + index`` must be a multiple of
    64 (unchecked). With AVX-512 the bits become bytes in one instruction (a mask register
    expanded to bytes); other CPUs get LLVM's equivalent sequence.
    """
    if not (isinstance(array, types.Array) and array.ndim == 1 and array.layout == "C" and array.dtype == types.uint8):
        return None
    if not isinstance(index, types.Integer) or not isinstance(word, types.Integer):
        return None
    sig = types.void(array, index, word)

    def codegen(context, builder, signature, args):
        array_type, _, word_type = signature.args
        data = context.make_array(array_type)(context, builder, args[0]).data
        bits = context.cast(builder, args[2], word_type, types.uint64)
        mask = builder.bitcast(bits, ir.VectorType(ir.IntType(1), 64))
        byte_vector = ir.VectorType(ir.IntType(8), 64)
        pixels = builder.select(mask, ir.Constant(byte_vector, [1] * 64), ir.Constant(byte_vector, [0] * 64))
        pointer = builder.bitcast(builder.gep(data, [args[1]]), ir.PointerType(byte_vector))
        store = builder.store(pixels, pointer, align=64)
        store.set_metadata("nontemporal", builder.module.add_metadata([ir.Constant(ir.IntType(32), 1)]))
        return context.get_dummy_value()

    return sig, codegen


_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


@intrinsic
def store_fence(typingctx):
    """Orders the streaming stores before it before any later store: ``sfence`` on x86
    (LLVM's own seq_cst fence becomes a locked instruction there, which need not order
    streaming stores), a full fence elsewhere."""
    sig = types.void()

    def codegen(context, builder, signature, args):
        if _X86:
            sfence = builder.module.declare_intrinsic("llvm.x86.sse.sfence", fnty=ir.FunctionType(ir.VoidType(), []))
            builder.call(sfence, [])
        else:
            builder.fence("seq_cst")
        return context.get_dummy_value()

    return sig, codegen
