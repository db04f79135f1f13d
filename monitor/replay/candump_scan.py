"""candump ``-L`` text to :class:`FrameBlock` rows in compiled code, for the
replay's compiled frame path (monitor.replay.logread.LogSource.blocks).

The scanner takes the common line, ``(<seconds>.<fraction>) <channel>
<hex id>#<hex data>`` (a classic data frame), in one pass over the bytes.
Every other non-blank line (remote, error and CAN FD frames, other number
spellings, non-ASCII text, corrupt lines) is marked for the line parser of
monitor.replay.logread, which reads it as the frame-by-frame replay does
and reports what it cannot read. A timestamp is the decimal it spells,
correctly rounded (its digits as an integer below 2**53, divided by the
power of ten), so it equals Python's ``float()`` of the same text.
"""

from __future__ import annotations

import numba
import numpy as np

import monitor.numba_cache  # noqa: F401  (numba's on-disk cache made process-safe before anything compiles)

__all__ = ["scan_lines", "LINE_BLANK", "LINE_FRAME", "LINE_OTHER"]

LINE_BLANK, LINE_FRAME, LINE_OTHER = 0, 1, 2
_TWO_53 = 1 << 53
#: exact powers of ten (10**k is exact, and so is its float for k <= 22)
_POW10 = np.array([float(10 ** k) for k in range(23)])


@numba.njit(cache=True, nogil=True, inline="always")
def _hex(c):  # pragma: no cover - compiled
    if 48 <= c <= 57:
        return c - 48
    if 65 <= c <= 70:
        return c - 55
    if 97 <= c <= 102:
        return c - 87
    return -1


@numba.njit(cache=True, nogil=True, inline="always")
def _space(c):  # pragma: no cover - compiled
    return c == 32 or c == 9 or c == 13


@numba.njit(cache=True, nogil=True)
def _scan_line(buf, a, b, row, t, can_id, extended, length, data):  # pragma: no cover - compiled
    """Line buf[a:b] (no newline): LINE_FRAME with the row filled in,
    LINE_BLANK, or LINE_OTHER."""
    i = a
    while i < b and _space(buf[i]):
        i += 1
    if i == b:
        return LINE_BLANK
    # anything but printable ASCII, space, tab and CR is for the line parser
    for k in range(i, b):
        c = buf[k]
        if c >= 127 or (c < 32 and not _space(c)):
            return LINE_OTHER
    if buf[i] != 40:  # "("
        return LINE_OTHER
    i += 1
    total = 0
    digits = 0
    while i < b and 48 <= buf[i] <= 57:
        total = total * 10 + (buf[i] - 48)
        digits += 1
        if total >= _TWO_53:
            return LINE_OTHER
        i += 1
    if digits == 0:
        return LINE_OTHER
    frac = 0
    if i < b and buf[i] == 46:  # "."
        i += 1
        while i < b and 48 <= buf[i] <= 57:
            total = total * 10 + (buf[i] - 48)
            frac += 1
            if total >= _TWO_53 or frac > 22:
                return LINE_OTHER
            i += 1
    if i >= b or buf[i] != 41:  # ")"
        return LINE_OTHER
    i += 1
    if i >= b or not _space(buf[i]):
        return LINE_OTHER
    while i < b and _space(buf[i]):
        i += 1
    if i == b:
        return LINE_OTHER
    while i < b and not _space(buf[i]):  # channel
        i += 1
    while i < b and _space(buf[i]):
        i += 1
    ident = 0
    nid = 0
    while i < b and _hex(buf[i]) >= 0:
        ident = ident * 16 + _hex(buf[i])
        nid += 1
        if nid > 8:
            return LINE_OTHER
        i += 1
    if nid == 0 or i >= b or buf[i] != 35:  # "#"
        return LINE_OTHER
    if ident & 0x20000000:  # error-frame flag: the line parser decides
        return LINE_OTHER
    i += 1
    n = 0
    while i + 1 < b and _hex(buf[i]) >= 0 and _hex(buf[i + 1]) >= 0:
        if n == 8:
            return LINE_OTHER  # more than 8 bytes: the line parser reports it
        data[row, n] = _hex(buf[i]) * 16 + _hex(buf[i + 1])
        n += 1
        i += 2
    if i < b and not _space(buf[i]):  # odd hex digit, "R", "#" (CAN FD), ...
        return LINE_OTHER
    t[row] = np.float64(total) / _POW10[frac]
    can_id[row] = ident & 0x1FFFFFFF
    extended[row] = nid > 3
    length[row] = n
    for k in range(n, data.shape[1]):
        data[row, k] = 0
    return LINE_FRAME


@numba.njit(cache=True, nogil=True)
def scan_lines(buf, t, can_id, extended, length, data, line_kind, line_start, line_stop):  # pragma: no cover
    """Scan every line of ``buf`` (uint8; lines end with a newline, the last
    one may not). Per line: its kind (LINE_*) and byte range; LINE_FRAME
    lines fill the next row of the frame arrays, LINE_OTHER lines reserve
    one (the caller fills or drops it). Returns (lines, rows)."""
    nlines = 0
    rows = 0
    a = 0
    n = buf.shape[0]
    while a < n:
        b = a
        while b < n and buf[b] != 10:
            b += 1
        kind = _scan_line(buf, a, b, rows, t, can_id, extended, length, data)
        line_kind[nlines] = kind
        line_start[nlines] = a
        line_stop[nlines] = b
        nlines += 1
        if kind != LINE_BLANK:
            rows += 1
        a = b + 1
    return nlines, rows
