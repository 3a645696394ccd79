"""A binary min-heap on three parallel arrays, compiled: the branch and bound's frontier.

Keys (float) order the entries, smaller first; among equal keys the deeper one (``dep``)
comes first, so that families of exact ties dive instead of sweeping level by level. Items
are int64 (the search stores node ids and, negated, pool slots of faces). The caller owns
the arrays (hk keys, hd depths, hi items; capacity = their length) and the size.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def _less(k1, d1, k2, d2):
    # smaller key first; equal keys: deeper first
    return k1 < k2 or (k1 == k2 and d1 > d2)


@njit(cache=True)
def push(hk, hd, hi, size, key, dep, item):
    i = size
    hk[i] = key
    hd[i] = dep
    hi[i] = item
    while i > 0:
        p = (i - 1) >> 1
        if _less(hk[i], hd[i], hk[p], hd[p]):
            hk[i], hk[p] = hk[p], hk[i]
            hd[i], hd[p] = hd[p], hd[i]
            hi[i], hi[p] = hi[p], hi[i]
            i = p
        else:
            break
    return size + 1


@njit(cache=True)
def pop(hk, hd, hi, size):
    size -= 1
    hk[0] = hk[size]
    hd[0] = hd[size]
    hi[0] = hi[size]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= size:
            break
        b = a + 1
        c = a
        if b < size and _less(hk[b], hd[b], hk[a], hd[a]):
            c = b
        if _less(hk[c], hd[c], hk[i], hd[i]):
            hk[i], hk[c] = hk[c], hk[i]
            hd[i], hd[c] = hd[c], hd[i]
            hi[i], hi[c] = hi[c], hi[i]
            i = c
        else:
            break
    return size
