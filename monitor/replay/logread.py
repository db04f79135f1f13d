"""Reading recorded CAN logs for replay, with errors that name the file and
the line or record.

Every format python-can's :func:`can.LogReader` reads works (candump ``.log``,
``.asc``, ``.blf``, ``.trc``, ``.csv``, ``.db``, ``.mf4`` when asammdf is
installed), also gzip-compressed (``.log.gz``, ...).

* candump ``.log`` files (plain or gzip) go through this module's own line
  parser: faster than python-can's reader, and a corrupt line is skipped
  and reported while the rest of the file still replays.
  :meth:`LogSource.blocks` reads them as FrameBlocks for the replay's
  compiled path: the common line is scanned in compiled code
  (monitor.replay.candump_scan), every other
  line goes through the same line parser, so the frames and problems are
  the same.
* Other text formats are read by python-can's reader class over a line
  counting wrapper, so an error names the line reached; binary formats name
  the record (frame) index. Such a reader cannot resume after an error: the
  part before it is replayed.

:class:`LogSource` yields :class:`can.Message` objects (or FrameBlocks)
and collects the problems in :attr:`LogSource.problems`; the replay reports
them after the readable part ran.

Frame times are checked here, once for both ways of reading: a frame whose time
is not finite (NaN, inf) is rejected; one more than ``max_time_jump_s`` (1 s)
from the log's clock (the previous accepted frame), and the first frame, pass
only when the next frame agrees with them within that (a silence in the log, at
most ``max_gap_s``), else they are rejected. Rejected frames are reported with
their line (record), so the replay never stores such a time nor makes cycles up
to it. Steps back in time are counted (:attr:`LogSource.steps_back`).
"""

from __future__ import annotations

import gzip
import io
import math
import pathlib
import re
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import can
import numpy as np
from can.io.generic import BinaryIOMessageReader, TextIOMessageReader
from can.io.player import MESSAGE_READERS

from monitor.busio.frame_block import FrameBlock
from monitor.errors import LogError
from monitor.replay.candump_scan import LINE_BLANK, LINE_OTHER, scan_lines

__all__ = ["LogSource", "LogProblem", "log_format", "candump_message"]

_CAN_ERR_FLAG = 0x20000000
_CAN_ERR_BUSERROR = 0x00000080

#: stop collecting individual problems after this many (they are still counted)
_MAX_PROBLEMS = 20
#: a frame stamped further than this from the log's clock (the time of the
#: previous accepted frame) [s] passes only when the next frame agrees with it
MAX_TIME_JUMP_S = 1.0
#: the longest silence a log may have [s]: the replay fills it with timer cycles
MAX_GAP_S = 3600.0


_LONE_CR = re.compile(rb"\r(?!\n)")


def candump_message(line: str) -> can.Message | None:
    """One candump ``-L`` line as a message; None for a blank line.
    ValueError / IndexError for a line that is not a record."""
    parts = line.split()
    if not parts:
        return None
    stamp, channel, frame = parts[0], parts[1], parts[2]
    if stamp[0] != "(" or stamp[-1] != ")":
        raise ValueError("timestamp not in parentheses")
    t = float(stamp[1:-1])
    ident, data = frame.split("#", 1)
    can_id = int(ident, 16)
    extended = len(ident) > 3
    head = data[:1]
    if head == "#":  # CAN FD: ##<flags><data>
        flags = int(data[1], 16)
        payload = bytearray.fromhex(data[2:])
        return can.Message(
            timestamp=t, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended, data=payload,
            is_fd=True, bitrate_switch=bool(flags & 1), error_state_indicator=bool(flags & 2),
            channel=channel, check=False,
        )
    if head == "R" or head == "r":
        dlc = int(data[1:]) if len(data) > 1 else 0
        return can.Message(timestamp=t, arbitration_id=can_id & 0x1FFFFFFF, is_extended_id=extended,
                           is_remote_frame=True, dlc=dlc, channel=channel, check=False)
    if can_id & _CAN_ERR_FLAG and can_id & _CAN_ERR_BUSERROR:
        return can.Message(timestamp=t, is_error_frame=True, channel=channel, check=False)
    payload = bytearray.fromhex(data)
    if len(payload) > 8:
        raise ValueError(f"{len(payload)} data bytes in a classic CAN frame")
    return can.Message(t, can_id & 0x1FFFFFFF, extended, False, False, channel, None, payload)


def _with_messages(block: FrameBlock, extra: dict[int, can.Message]) -> FrameBlock:
    """``block`` with rows ``extra`` (row -> message) filled in (wider when one is CAN FD)."""
    if any(len(m.data) > 8 for m in extra.values()):
        wide = np.zeros((block.data.shape[0], 64), np.uint8)
        wide[:, :block.data.shape[1]] = block.data
        block = FrameBlock(block.t, block.can_id, block.extended, block.kind, block.length, wide)
    if extra:
        packed = FrameBlock.from_messages(extra.values())
        idx = np.fromiter(extra.keys(), np.int64, len(extra))
        for name in ("t", "can_id", "extended", "kind", "length"):
            getattr(block, name)[idx] = getattr(packed, name)
        block.data[idx, :] = 0
        block.data[idx, :packed.data.shape[1]] = packed.data
    return block


def _concat(a: FrameBlock, b: FrameBlock) -> FrameBlock:
    """Rows of ``a`` then ``b`` (the wider payload width of the two)."""
    width = max(a.data.shape[1], b.data.shape[1])
    data = np.zeros((len(a) + len(b), width), np.uint8)
    data[:len(a), :a.data.shape[1]] = a.data
    data[len(a):, :b.data.shape[1]] = b.data
    return FrameBlock(np.concatenate([a.t, b.t]), np.concatenate([a.can_id, b.can_id]),
                      np.concatenate([a.extended, b.extended]), np.concatenate([a.kind, b.kind]),
                      np.concatenate([a.length, b.length]), data)


def _rows(block: FrameBlock, rows: int, keep: np.ndarray) -> FrameBlock:
    """The first ``rows`` rows of ``block`` where ``keep``."""
    if keep.all():
        sel = slice(0, rows)
        return FrameBlock(block.t[sel], block.can_id[sel], block.extended[sel], block.kind[sel], block.length[sel],
                          block.data[sel])
    idx = np.flatnonzero(keep)
    return FrameBlock(block.t[idx], block.can_id[idx], block.extended[idx], block.kind[idx], block.length[idx],
                      block.data[idx])


@dataclass(frozen=True)
class LogProblem:
    """One unreadable part of a log."""

    file: str
    where: str  #: "line 12" or "record 345"
    what: str
    fatal: bool  #: True when reading stopped here

    def __str__(self) -> str:
        tail = "; the frames before it were replayed" if self.fatal else "; line skipped"
        return f"{self.file}: {self.where}: {self.what}{tail}"


def log_format(path: str | pathlib.Path) -> tuple[str, bool]:
    """(suffix of the log format, gzip-compressed?) from the file name,
    e.g. ``('.log', True)`` for ``run.log.gz``."""
    p = pathlib.PurePath(path)
    suffixes = [s.lower() for s in p.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        if len(suffixes) < 2:
            raise LogError(f"{path}: a compressed log must be named like run.log.gz (format suffix before .gz)")
        return suffixes[-2], True
    if not suffixes:
        raise LogError(f"{path}: no file suffix; expected one of {', '.join(sorted(MESSAGE_READERS))} (optionally .gz)")
    return suffixes[-1], False


class _CountingLines:
    """Text file wrapper that counts the lines handed out."""

    def __init__(self, f: io.TextIOBase):
        self._f = f
        self.line = 0

    def __iter__(self):
        for line in self._f:
            self.line += 1
            yield line

    def __next__(self):
        line = next(self._f)
        self.line += 1
        return line

    def readline(self, *args):
        line = self._f.readline(*args)
        if line:
            self.line += 1
        return line

    def __getattr__(self, name):
        return getattr(self._f, name)


class LogSource:
    """Iterate the frames of one log file; problems are collected, not raised
    (except when the file cannot be opened at all: :class:`LogError`)."""

    def __init__(self, path: str | pathlib.Path, max_time_jump_s: float = MAX_TIME_JUMP_S,
                 max_gap_s: float = MAX_GAP_S):
        self.path = pathlib.Path(path)
        self.name = str(path)
        self.suffix, self.compressed = log_format(path)
        if self.suffix not in MESSAGE_READERS:
            raise LogError(f"{self.name}: unknown log format {self.suffix!r}; expected one of {', '.join(sorted(MESSAGE_READERS))}")
        if not self.path.is_file():
            raise LogError(f"{self.name}: no such log file")
        self.problems: list[LogProblem] = []
        self.bad_records = 0
        self.frames = 0
        self.max_time_jump_s = float(max_time_jump_s)
        self.bad_times = 0  #: frames rejected for their time (not finite, or outside the window)
        self.steps_back = 0  #: accepted frames stamped before the previous accepted one
        self.first_step_back: str | None = None  #: where the first of them is ("line 12")
        self._clock = math.nan  #: time of the last accepted frame [s]
        self._candidate: tuple | None = None  #: (time, where, item) of a frame held until the next agrees
        self._carry: tuple | None = None  #: (1-row FrameBlock, its line) of a frame held at a block's end
        self.max_gap_s = float(max_gap_s)
        self._deferred: list | None = None  #: problems of the block being read (line order restored after)

    # -- frame times (module doc) ------------------------------------------------
    def _reject_time(self, t: float, where: str, why: str) -> None:
        self.bad_times += 1
        self._problem(where, f"frame time {t!r} {why}; frame rejected", fatal=False)

    def _accept(self, t: float, where: str) -> None:
        clock = self._clock
        if t < clock:
            self.steps_back += 1
            if self.first_step_back is None:
                self.first_step_back = where
        self._clock = t

    def _admit(self, items, final: bool = True) -> Iterator:
        """(time, where, item) -> the items whose time passes (module doc): a
        frame more than ``max_time_jump_s`` from the log's clock (or the first
        frame) is held until the next frame agrees with it within that: then
        both pass (a silence in the log, at most ``max_gap_s``), else it is
        rejected. ``final``: decide a frame still held at the end (the first
        frame of a one-frame log passes, any other is rejected)."""
        w, gap = self.max_time_jump_s, self.max_gap_s
        for t, where, item in items:
            if t - t != 0.0:
                self._reject_time(t, where, "is not finite")
                continue
            cand = self._candidate
            if cand is not None:
                self._candidate = None
                clock = self._clock
                if abs(t - cand[0]) <= w and not abs(cand[0] - clock) > gap:
                    self._accept(cand[0], cand[1])
                    yield cand[2]
                elif abs(t - cand[0]) <= w:
                    self._reject_time(cand[0], cand[1], f"is {cand[0] - clock:+.6g} s from the previous frame's "
                                                        f"{clock!r}, a silence longer than {gap:g} s")
                else:
                    ref = clock if clock == clock else t
                    self._reject_time(cand[0], cand[1], f"is {cand[0] - ref:+.6g} s from the frames around it, more "
                                                        f"than {w:g} s")
            clock = self._clock
            if not abs(t - clock) <= w:  # also with no clock yet (NaN)
                self._candidate = (t, where, item)
                continue
            self._accept(t, where)
            yield item
        if final:
            yield from self._finish_candidate()

    def _finish_candidate(self) -> Iterator:
        cand, self._candidate = self._candidate, None
        if cand is None:
            return
        if self._clock != self._clock:  # the only frame of the log
            self._accept(cand[0], cand[1])
            yield cand[2]
        else:
            self._reject_time(cand[0], cand[1], f"is {cand[0] - self._clock:+.6g} s from the previous frame's "
                                                f"{self._clock!r} and no frame after it agrees")

    def _admit_block(self, block: FrameBlock, lines: np.ndarray) -> FrameBlock:
        """The rows of ``block`` whose time passes (``lines``: each row's line
        number); the common block (finite, every step within the window, no
        frame held) in one vectorized test. A frame held at the block's end
        is decided with the next block (:meth:`_finish_blocks` at the log's)."""
        carry = self._carry
        skip = 0
        if carry is not None:  # the frame held at the previous block's end comes first (held: not fed again)
            self._carry = None
            skip = 1
            block = _concat(carry[0], block)
            lines = np.concatenate([carry[1], lines])
            cand = self._candidate
            assert cand is not None  # the carried frame is the held candidate
            self._candidate = (cand[0], cand[1], 0)
        t = block.t
        if not len(t):
            return block
        clock = self._clock
        w = self.max_time_jump_s
        if self._candidate is None and clock == clock and np.isfinite(t).all():
            d = np.diff(t, prepend=clock)
            if (np.abs(d) <= w).all():
                back = np.flatnonzero(d < 0)
                if len(back):
                    self.steps_back += len(back)
                    if self.first_step_back is None:
                        self.first_step_back = f"line {int(lines[back[0]])}"
                self._clock = float(t[-1])
                return block
        rows = np.arange(len(t))
        keep = np.zeros(len(t), np.bool_)
        items = zip(t.tolist()[skip:], lines.tolist()[skip:], rows.tolist()[skip:])
        for k in self._admit(((float(x), f"line {int(n)}", int(r)) for x, n, r in items), final=False):
            keep[k] = True
        if self._candidate is not None:
            k = self._candidate[2]
            one = np.arange(len(t)) == k
            self._carry = (_rows(block, len(t), one), lines[k:k + 1])
        return _rows(block, len(t), keep)

    def _finish_blocks(self) -> FrameBlock | None:
        """After the last block: the frame still held, when it passes."""
        carry, self._carry = self._carry, None
        if self._candidate is None:
            return None
        self._candidate = (self._candidate[0], self._candidate[1], 0)
        passed = list(self._finish_candidate())
        return carry[0] if passed and carry is not None else None

    def _problem(self, where: str, what: str, fatal: bool) -> None:
        self.bad_records += 1
        if self._deferred is not None:  # a block's problems, put in line order by _flush_problems
            self._deferred.append((where, what, fatal))
            return
        if len(self.problems) < _MAX_PROBLEMS or fatal:
            self.problems.append(LogProblem(self.name, where, what, fatal))

    def _open_text(self) -> io.TextIOBase:
        if self.compressed:
            return gzip.open(self.path, "rt", encoding="utf-8", errors="replace", newline=None)
        return open(self.path, encoding="utf-8", errors="replace", newline=None)

    def __iter__(self) -> Iterator[can.Message]:
        yield from self._admit(self._candump() if self.suffix == ".log" else self._python_can())

    # -- candump -L (.log) ----------------------------------------------------
    def _candump(self) -> Iterator[tuple[float, str, can.Message]]:
        lineno = 0
        f = self._open_text()
        try:
            lines = iter(f)
            while True:
                try:
                    line = next(lines)
                except StopIteration:
                    return
                except (EOFError, OSError, zlib.error) as exc:  # truncated / corrupt gzip stream
                    self._truncated(lineno, exc)
                    return
                lineno += 1
                try:
                    msg = candump_message(line)
                except (ValueError, IndexError) as exc:
                    self._bad_line(lineno, line, exc)
                    continue
                if msg is not None:
                    self.frames += 1
                    yield msg.timestamp, f"line {lineno}", msg
        finally:
            f.close()

    def _truncated(self, lines_read: int, exc: BaseException) -> None:
        self._problem(f"line {lines_read + 1}", f"compressed data ends or is corrupt ({exc})", fatal=True)

    def _bad_line(self, lineno: int, line: str, exc: BaseException) -> None:
        shown = line.strip()
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        self._problem(f"line {lineno}", f"not a candump -L record ({exc}): {shown!r}", fatal=False)

    # -- as FrameBlocks (the replay's compiled frame path) -------------------------
    def blocks(self, max_frames: int = 65536) -> Iterator[FrameBlock]:
        """The log's frames as FrameBlocks of at most about
        ``max_frames`` rows, the same frames (and problems) as iterating
        the source. candump files go through the compiled scanner
        (monitor.replay.candump_scan); other formats are read as messages
        and packed."""
        if self.suffix == ".log":
            yield from self._candump_blocks(max_frames)
            return
        batch: list[can.Message] = []
        for msg in self:
            batch.append(msg)
            if len(batch) >= max_frames:
                yield FrameBlock.from_messages(batch)
                batch = []
        if batch:
            yield FrameBlock.from_messages(batch)

    def _candump_blocks(self, max_frames: int) -> Iterator[FrameBlock]:
        chunk_bytes = max(4096, max_frames * 48)  # a classic-frame line is about 40-50 bytes
        lineno = 0
        rest = b""
        f = gzip.open(self.path, "rb") if self.compressed else open(self.path, "rb")
        try:
            while True:
                error = None
                try:
                    raw = f.read1(chunk_bytes) if self.compressed else f.read(chunk_bytes)
                except (EOFError, OSError, zlib.error) as exc:  # truncated / corrupt gzip stream
                    raw, error = b"", exc
                at_end = not raw
                buf = rest + raw
                if not at_end:
                    cut = buf.rfind(b"\n") + 1
                    buf, rest = buf[:cut], buf[cut:]
                elif error is not None:
                    buf, rest = b"", b""  # a last line without its end is lost with the stream, as in the text reader
                if buf:
                    self._deferred = []
                    try:
                        block, row_lines, lines = self._scan(buf, lineno)
                        if block is not None and len(block):
                            self.frames += len(block)
                            block = self._admit_block(block, row_lines)
                    finally:
                        self._flush_problems()
                    lineno += lines
                    if block is not None and len(block):
                        yield block
                if error is not None or at_end:
                    self._deferred = []
                    try:
                        last = self._finish_blocks()
                    finally:
                        self._flush_problems()
                    if last is not None and len(last):
                        yield last
                if error is not None:
                    self._truncated(lineno, error)
                    return
                if at_end:
                    return
        finally:
            f.close()

    def _flush_problems(self) -> None:
        """The block's problems in line order, as reading line by line meets them."""
        deferred, self._deferred = self._deferred or [], None
        deferred.sort(key=lambda p: int(p[0].split()[-1]))
        for where, what, fatal in deferred:
            self.bad_records -= 1  # counted when deferred
            self._problem(where, what, fatal)

    def _scan(self, buf: bytes, lineno: int) -> tuple[FrameBlock | None, np.ndarray, int]:
        """(frames of the complete lines in ``buf``, each frame's line number, number of lines)."""
        if _LONE_CR.search(buf):  # a bare CR ends a line in the text reader: read these lines as text
            return self._scan_text(buf, lineno)
        arr = np.frombuffer(buf, np.uint8)
        nmax = buf.count(b"\n") + 1
        block = FrameBlock.empty(nmax)
        kinds = np.zeros(nmax, np.uint8)
        starts = np.zeros(nmax, np.int64)
        stops = np.zeros(nmax, np.int64)
        nlines, rows = scan_lines(arr, block.t, block.can_id, block.extended, block.length, block.data,
                                  kinds, starts, stops)
        keep = np.ones(rows, np.bool_)
        row_lines = lineno + 1 + np.flatnonzero(kinds[:nlines] != LINE_BLANK)
        other = np.flatnonzero(kinds[:nlines] == LINE_OTHER)
        if len(other):
            row_of_line = np.cumsum(kinds[:nlines] != LINE_BLANK) - 1
            extra: dict[int, can.Message] = {}
            for k in other.tolist():
                line = buf[starts[k]:stops[k]].decode("utf-8", errors="replace")
                row = int(row_of_line[k])
                try:
                    msg = candump_message(line)
                except (ValueError, IndexError) as exc:
                    self._bad_line(lineno + k + 1, line, exc)
                    keep[row] = False
                    continue
                if msg is None:  # blank to the text reader (other whitespace)
                    keep[row] = False
                    continue
                extra[row] = msg
            block = _with_messages(block, extra)
        return _rows(block, rows, keep), row_lines[:rows][keep], nlines

    def _scan_text(self, buf: bytes, lineno: int) -> tuple[FrameBlock | None, np.ndarray, int]:
        msgs = []
        row_lines = []
        n = 0
        for n, line in enumerate(io.StringIO(buf.decode("utf-8", errors="replace"), newline=None), 1):
            try:
                msg = candump_message(line)
            except (ValueError, IndexError) as exc:
                self._bad_line(lineno + n, line, exc)
                continue
            if msg is not None:
                msgs.append(msg)
                row_lines.append(lineno + n)
        return FrameBlock.from_messages(msgs), np.array(row_lines, np.int64), n

    # -- every other format, through python-can ----------------------------------
    def _python_can(self) -> Iterator[tuple[float, str, can.Message]]:
        reader_cls = MESSAGE_READERS[self.suffix]
        counter: _CountingLines | None = None
        handle: Any  # what the reader class takes: a text stream, a binary file or the path
        if issubclass(reader_cls, TextIOMessageReader):
            counter = _CountingLines(self._open_text())
            handle = counter
        elif issubclass(reader_cls, BinaryIOMessageReader):
            handle = gzip.open(self.path, "rb") if self.compressed else open(self.path, "rb")
        else:  # database-backed formats (.db, .mf4) open the path themselves
            if self.compressed:
                raise LogError(f"{self.name}: {self.suffix} logs cannot be read compressed; decompress it first")
            handle = str(self.path)
        try:
            try:
                reader = reader_cls(handle)
            except Exception as exc:  # noqa: BLE001 - any reader failure on the header is a bad file
                raise LogError(f"{self.name}: cannot read the {self.suffix} header: {exc}") from None
            it = iter(reader)
            while True:
                try:
                    msg = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # noqa: BLE001 - third-party parsers raise anything on corrupt input
                    where = f"line {counter.line}" if counter is not None else f"record {self.frames + 1}"
                    self._problem(where, f"{type(exc).__name__}: {exc}", fatal=True)
                    return
                self.frames += 1
                yield msg.timestamp, f"line {counter.line}" if counter is not None else f"record {self.frames}", msg
        finally:
            close = getattr(handle, "close", None)
            if close is not None:
                close()
