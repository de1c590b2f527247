"""Reference-count-free array views and wraparound-free indices for the compiled kernels' hot loops.

numba increments and decrements the reference count of an array (an atomic operation on its
meminfo) wherever a function -- inlined or not -- takes it as an argument, unless its
reference-pruning pass can pair them up; in the large derivative function it cannot.  Two
threads of a parallel batch that share arrays (the aero model, the aircraft constants) then
also fight over the same cache line.  :func:`borrow` returns a view of an array -- or of every
array inside a tuple / NamedTuple -- with a null meminfo, so those operations become no-ops.

The view does not keep its data alive: use it only while the original array is referenced
(inside the kernel that received the original as an argument).

:data:`_ix` casts an index computed at run time to unsigned (``x[_ix(v)]``): numba emits
negative-index wraparound (a compare and a conditional move on the load's address) for every
signed index it cannot prove non-negative, none for unsigned ones.  In the aero evaluation,
interval look-ups, engine table and input rows that was 13 % of an RK4 step with the S-3B
truth model (1.53 -> 1.34 us, bit-identical).  Mixed unsigned/signed arithmetic gives floats in
numba, so the cast goes at the index, and offsets added to an unsigned index are cast too.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _null_meminfo(context, builder, ty, value):  # type: ignore[no-untyped-def]
    ary = cgutils.create_struct_proxy(ty)(context, builder, value=value)
    ary.meminfo = cgutils.get_null_value(ary.meminfo.type)
    ary.parent = cgutils.get_null_value(ary.parent.type)
    return ary._getvalue()


@intrinsic
def borrow(typingctx, obj):  # type: ignore[no-untyped-def]
    """A meminfo-less view of an array, or a tuple with every array member so viewed."""
    if isinstance(obj, types.Array):
        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            return _null_meminfo(context, builder, obj, args[0])
        return obj(obj), codegen
    if isinstance(obj, types.BaseTuple):
        def codegen_tuple(context, builder, sig, args):  # type: ignore[no-untyped-def]
            val = args[0]
            for i, ty in enumerate(obj.types):
                if isinstance(ty, types.Array):
                    item = builder.extract_value(val, i)
                    val = builder.insert_value(val, _null_meminfo(context, builder, ty, item), i)
                elif context.enable_nrt and ty.is_internal is False:  # pragma: no cover - non-array members
                    pass
            return val
        return obj(obj), codegen_tuple
    return None


_ix = np.uint64
