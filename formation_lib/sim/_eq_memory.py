"""Raw loads and stores for the compiled kernels (private; numba intrinsics).

Arrays reach the per-step functions as raw addresses, not as arrays: numba gives every array
argument of a called or inlined function an atomic reference-count increment and decrement,
and in this loop's branchy code its pruning pass does not remove them; profiled (perf), those
atomics were ~60 % of the scalar kernel's time. The kernels take the arrays (so they stay
alive for the whole call) and hand their data addresses down; engine.run checks the layouts.
Part of the kernels' equations (:mod:`formation_lib.sim._equations` lists them all).
"""

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _pointer(builder, addr, elem):
    return builder.inttoptr(addr, ir.PointerType(elem))


@intrinsic
def load(typingctx, addr, index):
    """The float64 at ``index`` of the buffer at address ``addr``."""
    def codegen(context, builder, sig, args):
        return builder.load(builder.gep(_pointer(builder, args[0], ir.DoubleType()),
                                        [args[1]]))
    return types.float64(types.uintp, types.intp), codegen


@intrinsic
def store(typingctx, addr, index, value):
    """Write the float64 ``value`` at ``index`` of the buffer at address ``addr``."""
    def codegen(context, builder, sig, args):
        builder.store(args[2], builder.gep(_pointer(builder, args[0], ir.DoubleType()),
                                           [args[1]]))
        return context.get_dummy_value()
    return types.void(types.uintp, types.intp, types.float64), codegen


@intrinsic
def store_flag(typingctx, addr, index, value):
    """Write the bool ``value`` (one byte, as numpy stores bool) at ``index``."""
    def codegen(context, builder, sig, args):
        byte = builder.zext(args[2], ir.IntType(8))
        builder.store(byte, builder.gep(_pointer(builder, args[0], ir.IntType(8)), [args[1]]))
        return context.get_dummy_value()
    return types.void(types.uintp, types.intp, types.boolean), codegen


@intrinsic
def load_float(typingctx, addr, index):
    """The float64 at ``index`` of the buffer whose address is the float ``addr`` (exact:
    user-space addresses are below 2^53). A user function's parameters, when more of them than
    a kernel row has room for, travel as such an address (:mod:`formation_lib.sim._custom`)."""
    def codegen(context, builder, sig, args):
        at = builder.fptoui(args[0], ir.IntType(64))
        index = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.load(builder.gep(_pointer(builder, at, ir.DoubleType()), [index]))
    return types.float64(types.float64, index), codegen
