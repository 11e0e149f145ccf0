"""CPython 3.10/3.11's ``math.hypot`` of two floats, compiled, to the bit.

The world's moves measure lengths with Python's ``math.hypot``, which is not libm's ``hypot``
(numpy's and numba's): since 3.10 it is correctly rounded in nearly every case, libm's need
not be, and the two differ in the last bit on a few inputs in a thousand. A compiled move must
give the episode's floats exactly, so it takes this one: the algorithm of CPython 3.10 and
3.11's ``vector_norm`` with two values (scale by a power of two, square each half of a
Veltkamp split, sum in compensated parts, one differential correction of the square root), in
the same IEEE operations in the same order. CPython 3.12 changed that algorithm, so
:data:`MATCHES_PYTHON` says whether this interpreter's ``math.hypot`` is this one; callers
take the Python path where it is not. ``tests/test_world.py`` checks it against ``math.hypot``
on random, near-tie, tiny, huge, subnormal and special inputs.
"""

from __future__ import annotations

import math
import sys

from numba import njit

_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's constant, halves a double's 53 bits
# CPython 3.10 and 3.11 share this vector_norm; 3.12 squares with fma and sums in two parts
MATCHES_PYTHON = sys.implementation.name == "cpython" and sys.version_info[:2] in ((3, 10),
                                                                                 (3, 11))


@njit(cache=True)
def hypot(a: float, b: float) -> float:  # pragma: no cover - compiled
    """``math.hypot(a, b)`` of CPython 3.10/3.11, bit for bit."""
    x, y = abs(a), abs(b)
    top = 0.0  # the larger magnitude, NaNs passed over, as CPython finds it
    if x > top:
        top = x
    if y > top:
        top = y
    if math.isinf(top):
        return top
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if top == 0.0:
        return top
    _, e = math.frexp(top)
    csum, f1, f2, f3 = 1.0, 0.0, 0.0, 0.0  # the sum starts at 1: |csum| >= every term
    if e < -1023:  # subnormal: divided by the larger one, no correction
        for v in (x, y):
            q = v / top
            q = q * q
            old = csum
            csum += q
            f1 += (old - csum) + q
        return top * math.sqrt(csum - 1.0 + f1)
    scale = math.ldexp(1.0, -e)
    for v in (x, y):
        v *= scale
        t = v * _SPLIT
        hi = t - (t - v)
        lo = v - hi
        q = hi * hi
        old = csum
        csum += q
        f1 += (old - csum) + q
        q = 2.0 * hi * lo
        old = csum
        csum += q
        f2 += (old - csum) + q
        f3 += lo * lo
    h = math.sqrt(csum - 1.0 + (f1 + f2 + f3))
    t = h * _SPLIT  # the residual of h * h against the sum, in the same parts
    hi = t - (t - h)
    lo = h - hi
    q = -hi * hi
    old = csum
    csum += q
    f1 += (old - csum) + q
    q = -2.0 * hi * lo
    old = csum
    csum += q
    f2 += (old - csum) + q
    q = -lo * lo
    old = csum
    csum += q
    f3 += (old - csum) + q
    q = csum - 1.0 + (f1 + f2 + f3)
    return (h + q / (2.0 * h)) / scale
