"""Keep freed memory in the process for the next tensor (glibc's malloc only).

PyTorch allocates CPU tensors with plain ``malloc``. By default glibc hands blocks of a few
megabytes back to the system when they are freed, so the next tensor of that size is mapped
afresh and the kernel zero-fills every page on first touch. The monitors' batched passes
allocate and free tensors of that size thousands of times per drive; with freed memory kept
for reuse they run markedly faster (``bench/sfam.py`` times both settings).
This is what preloading jemalloc or tcmalloc does for PyTorch on a CPU, without a library
to install.
"""

from __future__ import annotations

import ctypes

# mallopt parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: glibc's largest mmap threshold on 64-bit systems: blocks up to this size come from the heap.
MMAP_THRESHOLD = 32 * 1024 * 1024
#: Free memory at the top of the heap kept before any is handed back.
TRIM_THRESHOLD = 1024 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Tune glibc's malloc to keep freed blocks for reuse; whether it was (False where the C
    library is not glibc). Process-wide: meant for the command line and the benchmarks."""
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # noqa: B018 (glibc only: raises AttributeError elsewhere)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # Setting either threshold also stops glibc from adjusting them as it goes.
    return bool(
        mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
