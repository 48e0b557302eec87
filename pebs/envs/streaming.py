"""Streaming (non-temporal) stores for numba kernels that write large images.

The image stacks of a step (12.6 MB a player at B = 256, R = 128) are far larger than the
caches by the time they are written again, so an ordinary store first reads each cache
line from memory ("read for ownership") and then writes it back: twice the traffic. A
streaming store writes whole lines without reading them. Measured on this project's 2-core
machine, filling a cold 12.6 MB buffer took 1.19 ms with ordinary stores and 0.46 ms with
streaming ones (the speed of ``memset``).

Streaming stores are weakly ordered: a kernel ends its writes with :func:`store_fence`
before other threads may read them. On CPUs without them LLVM emits ordinary stores.
"""
from __future__ import annotations

import platform

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


@intrinsic
def store_streaming(typingctx, array, index, value):
    """``array[index] = value`` as a non-temporal store (``array``: 1-d, C-contiguous;
    ``index`` unchecked, non-negative)."""
    if not (isinstance(array, types.Array) and array.ndim == 1 and array.layout == "C"):
        return None
    if not isinstance(index, types.Integer):
        return None
    sig = types.void(array, index, value)

    def codegen(context, builder, signature, args):
        array_type, _, value_type = signature.args
        data = context.make_array(array_type)(context, builder, args[0]).data
        item = context.cast(builder, args[2], value_type, array_type.dtype)
        pointer = builder.gep(data, [args[1]])
        store = builder.store(item, pointer)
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
