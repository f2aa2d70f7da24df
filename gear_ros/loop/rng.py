"""
Counter-based random numbers: Philox4x64-10 (Salmon et al., SC'11) compiled with numba.

Every draw is a pure function of ``(seed, stream, step, block)``: the key is ``(seed, stream)``
and the counter ``(step, block, 0, 0)``. A process that computes step ``k`` gets the same
numbers whatever it computed before (a restarted plant, the offline solver, a Monte Carlo
worker), which is what makes the emulated loop reproducible over DDS.

The generator is the one behind :class:`numpy.random.Philox` (same constants, same round
function); ``numpy.random.Philox(key=[seed, stream], counter=c).random_raw(4)`` returns the block
of counter ``c + 1`` (numpy increments before it draws), which the tests check word for word.
"""
import math

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
import numpy as np

_M0 = np.uint64(0xD2E7470EE14C6C93)
_M1 = np.uint64(0xCA5A826395121157)
_W0 = np.uint64(0x9E3779B97F4A7C15)
_W1 = np.uint64(0xBB67AE8584CAA73B)
_LO32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S11 = np.uint64(11)
_2M53 = 2.0 ** -53

# Streams: one per chain, so turning one chain on never changes another chain's draws.
SENSOR, ACTUATOR, LOAD = 1, 2, 3


@intrinsic
def _mulhilo(typingctx, a, b):
    """Return the high and low 64-bit words of the 128-bit product ``a * b`` (one LLVM mul)."""
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        p = builder.mul(builder.zext(args[0], i128), builder.zext(args[1], i128))
        hi = builder.trunc(builder.lshr(p, ir.Constant(i128, 64)), ir.IntType(64))
        lo = builder.trunc(p, ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, (hi, lo))
    return sig, codegen


@njit(cache=True, inline='always')
def mulhilo_split(a, b):
    """Return ``(hi, lo)`` of ``a * b`` from 32-bit halves (portable check of the intrinsic)."""
    a_lo = a & _LO32
    a_hi = a >> _S32
    b_lo = b & _LO32
    b_hi = b >> _S32
    p_ll = a_lo * b_lo
    p_lh = a_lo * b_hi
    p_hl = a_hi * b_lo
    p_hh = a_hi * b_hi
    mid = (p_ll >> _S32) + (p_lh & _LO32) + (p_hl & _LO32)
    hi = p_hh + (p_lh >> _S32) + (p_hl >> _S32) + (mid >> _S32)
    return hi, a * b


@njit(cache=True, inline='always')
def philox4x64(c0, c1, c2, c3, k0, k1):
    """
    Philox4x64-10 block function.

    Parameters
    ----------
    c0, c1, c2, c3 : numpy.uint64
        Counter words.
    k0, k1 : numpy.uint64
        Key words.

    Returns
    -------
    tuple of 4 numpy.uint64
        The random block.

    """
    for r in range(10):
        if r:
            k0 = k0 + _W0
            k1 = k1 + _W1
        hi0, lo0 = _mulhilo(_M0, c0)
        hi1, lo1 = _mulhilo(_M1, c2)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


@njit(cache=True, inline='always')
def to_unit(w):
    """Map a 64-bit word to a double in ``(0, 1]`` (top 53 bits; never 0, safe for log)."""
    return ((w >> _S11) + np.uint64(1)) * _2M53


@njit(cache=True, inline='always')
def uniforms(seed, stream, step, block):
    """Return four uniforms in ``(0, 1]`` keyed by ``(seed, stream, step, block)``."""
    w0, w1, w2, w3 = philox4x64(np.uint64(step), np.uint64(block), np.uint64(0),
                                np.uint64(0), np.uint64(seed), np.uint64(stream))
    return to_unit(w0), to_unit(w1), to_unit(w2), to_unit(w3)


@njit(cache=True, inline='always')
def box_muller(u1, u2):
    """Two independent standard normals from two uniforms in ``(0, 1]``."""
    r = math.sqrt(-2.0 * math.log(u1))
    a = 2.0 * math.pi * u2
    return r * math.cos(a), r * math.sin(a)


@njit(cache=True, inline='always')
def normals(seed, stream, step, block):
    """Return four standard normals keyed by ``(seed, stream, step, block)`` (Box-Muller)."""
    u0, u1, u2, u3 = uniforms(seed, stream, step, block)
    z0, z1 = box_muller(u0, u1)
    z2, z3 = box_muller(u2, u3)
    return z0, z1, z2, z3


def raw_block(seed, stream, step, block=0):
    """Return the Philox block for ``(seed, stream, step, block)`` as a numpy uint64 array."""
    return np.array(philox4x64(np.uint64(step), np.uint64(block), np.uint64(0), np.uint64(0),
                               np.uint64(seed), np.uint64(stream)), dtype=np.uint64)
