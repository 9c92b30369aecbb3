"""A cycle counter the kernels can read: ``cycles()`` is LLVM's ``readcyclecounter`` (the time
stamp counter on x86, which ticks at a constant rate on current CPUs; 0 on a target without
one). Only differences taken on one thread mean anything, and only as relative times: the
parallel MD weighs its bands by them (forces._rebalance)."""

from llvmlite import ir
from numba.core import types
from numba.core.extending import intrinsic


@intrinsic
def cycles(typingctx):
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])
    return types.int64(), codegen
