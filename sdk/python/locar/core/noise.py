"""Fast Gaussian noise for the kernels, still driven by the filter's explicit ``numpy.random.Generator``.

Drawing tens of thousands of normals per range with ``Generator.standard_normal`` costs more than the
whole weight update. Instead the filter draws, once, a table of 2^16 standard normals from its Generator,
and each kernel call gets one 64-bit seed from the same Generator; inside the kernel an xorshift64*
stream picks table entries (four 16-bit indices per step). The noise is then a fine discrete
approximation of N(0, 1) (65,536 atoms), deterministic for a given Generator seed, at ~1 ns per draw.
"""

from __future__ import annotations

import numpy as np
from numba import njit

TABLE_BITS = 16
TABLE_SIZE = 1 << TABLE_BITS


def normal_table(rng: np.random.Generator) -> np.ndarray:
    """(2^16,) float32 standard normals, drawn once per filter."""
    return rng.standard_normal(TABLE_SIZE).astype(np.float32)


def kernel_seed(rng: np.random.Generator) -> np.uint64:
    """A non-zero 64-bit seed for one kernel call."""
    return np.uint64(int(rng.integers(1, 2**63 - 1)))


@njit(cache=True, inline="always")
def xorshift_step(state):
    """One xorshift64* step: returns (new state, 64 scrambled output bits)."""
    state ^= state >> np.uint64(12)
    state ^= state << np.uint64(25)
    state ^= state >> np.uint64(27)
    return state, state * np.uint64(2685821657736338717)


@njit(cache=True, nogil=True)
def fill_normals(table, seed, out):
    """Fill a flat float32 array with table normals (for tests of the noise source)."""
    state = np.uint64(seed) | np.uint64(1)
    mask = np.uint64(TABLE_SIZE - 1)
    n = out.shape[0]
    i = 0
    while i < n:
        state, r = xorshift_step(state)
        for shift in (48, 32, 16, 0):
            if i < n:
                out[i] = table[(r >> np.uint64(shift)) & mask]
                i += 1
