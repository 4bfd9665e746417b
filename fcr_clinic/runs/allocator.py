"""Keep freed memory in the process instead of handing it back to the system at once (glibc).

glibc's malloc serves arrays above a dynamic threshold (128 KiB at start) with ``mmap`` and
returns the free top of its heap to the system as soon as 128 KiB or more lie free there.  The
Monte Carlo uncertainty of every patient allocates and frees temporaries of 80-700 KiB hundreds
of times: with those defaults each new temporary is fresh memory whose pages fault in one by one,
which costs a third of a patient's time (measured in ``bench/``: 15.0 ms with the defaults,
10.4 ms with these settings, the analysis without uncertainty 4.5 ms in both).

:func:`keep_freed_memory` raises both thresholds (``mallopt``): freed blocks up to
:data:`MMAP_THRESHOLD` are reused by the next allocation.  The process's peak memory is
unchanged (the same arrays are alive at the peak); only its return of memory to the system
waits for the end of the process.  The command line and its worker processes call it; on other
C libraries or systems it does nothing.
"""

from __future__ import annotations

import ctypes
import sys

#: Blocks at least this large still come from ``mmap`` (whole radiographs): given back when freed.
MMAP_THRESHOLD = 32 * 2**20
#: The free top of the heap is given back to the system only beyond this.
TRIM_THRESHOLD = 256 * 2**20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc <malloc.h>

_applied: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's malloc to reuse freed memory (module docstring); True when applied.

    Idempotent and cheap: every process that runs analyses may call it.
    """
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if sys.platform.startswith("linux"):
        try:
            mallopt = ctypes.CDLL(None).mallopt
        except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
            return _applied
        mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
        _applied = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD,
                                                                                   TRIM_THRESHOLD))
    return _applied
