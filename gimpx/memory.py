"""Keep the memory of freed arrays in the process for the next load step (glibc's malloc).

Every load step builds arrays of the same large sizes again: the pattern's CSR arrays, the
points' strains and stresses (the stencil's weights and gradients are written into the last
step's arrays: :func:`gimpx.build_stencil`'s ``recycle``). glibc serves each block above 32
MiB by ``mmap`` and returns it to the system when it is freed, so the next step's arrays of
the same size arrive as fresh pages: the kernel faults and zeroes every page on its first
write. On the virtual machines gimpx is measured on, that cost a fifth of a 1e6-point 2D
uGIMP load step before the stencil's arrays were reused, and less since (docs/performance.md
3b). :func:`keep_freed_memory` tells glibc to serve large blocks from its heap and to keep
freed memory there (``mallopt``), so the next step reuses pages it already holds. The
process then keeps its peak memory until it ends, which a simulation process does anyway.

``gimpx run`` (the command line) turns this on; ``GIMPX_KEEP_FREED_MEMORY=0`` leaves the
allocator alone. From one's own code, call :func:`keep_freed_memory` once before the run. On a
C library other than glibc (macOS, musl) it does nothing and returns False.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4

#: the environment variable that turns :func:`keep_freed_memory` off when set to "0"
ENVIRONMENT = "GIMPX_KEEP_FREED_MEMORY"


def _glibc():
    """glibc's handle when this process runs on it, else None."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
        libc.gnu_get_libc_version.restype = ctypes.c_char_p
        libc.gnu_get_libc_version()
    except (OSError, AttributeError):
        return None
    return libc


def keep_freed_memory(enable: bool = True) -> bool:
    """Serve large arrays from glibc's heap and keep freed memory in the process, or
    (``enable=False``) return to glibc's default limits (mmap for large blocks, trimming at
    128 KiB; glibc's dynamic mmap threshold stays off, as after any ``mallopt``).

    Args:
        enable: keep (True) or return (False) freed memory.

    Returns:
        Whether the setting was applied: False on another C library, or when
        ``GIMPX_KEEP_FREED_MEMORY=0`` asks to leave the allocator alone.
    """
    if enable and os.environ.get(ENVIRONMENT, "1").strip() == "0":
        return False
    libc = _glibc()
    if libc is None:
        return False
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    libc.mallopt.restype = ctypes.c_int
    if enable:
        ok = libc.mallopt(M_MMAP_MAX, 0) and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1)
    else:
        ok = libc.mallopt(M_MMAP_MAX, 65536) and libc.mallopt(M_TRIM_THRESHOLD, 128 * 1024)
    return bool(ok)


def heap_bytes() -> tuple[int, int] | None:
    """glibc's bytes held in its heap (arena) and in mmapped blocks (``mallinfo2``), or None
    on another C library or an older glibc."""
    libc = _glibc()
    if libc is None or not hasattr(libc, "mallinfo2"):
        return None

    class MallInfo2(ctypes.Structure):
        _fields_ = [(name, ctypes.c_size_t) for name in (
            "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks",
            "uordblks", "fordblks", "keepcost")]

    libc.mallinfo2.restype = MallInfo2
    info = libc.mallinfo2()
    return int(info.arena), int(info.hblkhd)
