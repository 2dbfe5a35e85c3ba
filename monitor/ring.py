"""A bounded, drop-oldest ring of float64 rows in shared memory, one writer, one reader.

The run's process writes a row per step with a few stores and never waits (no lock, no
system call, no thread): a reader that falls behind loses the oldest rows, which the writer
overwrites. Each slot starts with the row's index, written last, so that the reader can tell
a slot it copied while the writer was overwriting it (it then drops that row, counted).

The memory is an anonymous file (``memfd_create``, else an unlinked temporary file) whose
descriptor the reader's process inherits: nothing is left behind when either process dies.
"""

from __future__ import annotations

import mmap
import os
import tempfile

import numpy as np

#: slot header: the row index (as float64; -1 while the slot is being written)
HEADER = 1
#: the counter's place: the first float64 of the file (rows written so far)
COUNTER = 1


def _anonymous_file(size: int) -> int:
    """A descriptor of an anonymous file of ``size`` bytes, inheritable by a child."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("gimbal-monitor", 0)  # not MFD_CLOEXEC: the child inherits it
    else:
        handle = tempfile.TemporaryFile()
        fd = os.dup(handle.fileno())
        handle.close()
        os.set_inheritable(fd, True)
    os.ftruncate(fd, size)
    return fd


class Ring:
    """``capacity`` slots of ``width`` float64 values after a header, in shared memory.

    Parameters
    ----------
    capacity : int
        Rows kept for a reader that falls behind (the oldest go first).
    width : int
        Values per row.
    fd : int, optional
        The descriptor of an existing ring's memory (the reader's side); None: create one.
    """

    def __init__(self, capacity: int, width: int, fd: int | None = None):
        if capacity < 1 or width < 1:
            raise ValueError(f"capacity and width must be >= 1, got {capacity}, {width}")
        self.capacity, self.width = capacity, width
        size = 8 * (COUNTER + capacity * (HEADER + width))
        self.fd = _anonymous_file(size) if fd is None else fd
        self._map = mmap.mmap(self.fd, size)
        whole = np.frombuffer(self._map, dtype=np.float64)
        self._counter = whole[:COUNTER]
        self._slots = whole[COUNTER:].reshape(capacity, HEADER + width)
        self.read_count = 0   # reader: rows taken so far (the next index it wants)
        self.dropped = 0      # reader: rows lost (overwritten before they were read)

    def spec(self) -> dict:
        """What the reader's process needs to attach (the descriptor must be inherited)."""
        return {"fd": self.fd, "capacity": self.capacity, "width": self.width}

    @classmethod
    def attach(cls, spec: dict) -> Ring:
        return cls(spec["capacity"], spec["width"], fd=spec["fd"])

    # the writer's side -------------------------------------------------------------------

    def write(self, index: int, values) -> None:
        """Store row ``index`` (0, 1, 2 ... in order; ``values`` of ``width`` floats)."""
        slot = self._slots[index % self.capacity]
        slot[0] = -1.0
        slot[HEADER:] = values
        slot[0] = index
        self._counter[0] = index + 1

    @property
    def written(self) -> int:
        return int(self._counter[0])

    # the reader's side -------------------------------------------------------------------

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows written since the last read: (their indices, rows). Rows the writer
        overwrote before or while they were copied are left out and counted in
        :attr:`dropped`."""
        end = self.written
        start = max(self.read_count, end - self.capacity)
        picked = np.arange(start, end)
        copy = self._slots[picked % self.capacity].copy()
        after = self._slots[picked % self.capacity, 0]  # -1 or a newer index: overwritten
        good = (copy[:, 0] == picked) & (after == picked)
        self.dropped += (start - self.read_count) + int(np.count_nonzero(~good))
        self.read_count = max(self.read_count, end)
        return picked[good], copy[good, HEADER:]

    def close(self) -> None:
        self._counter = self._slots = None
        try:
            self._map.close()
        except BufferError:  # a view still alive: the mapping goes with the process
            pass
        try:
            os.close(self.fd)
        except OSError:
            pass
