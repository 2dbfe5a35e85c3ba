"""The run's side of the live view: hands each recorded row to the server process and never
waits for it.

Per step, :meth:`Monitor.observe` (the master's observer, cosim/master.py) writes the row and
the pacer's counts into a shared-memory ring (monitor/ring.py): a few stores, no lock, no
system call. The move to the start's samples go into a second ring the same way. Rarer
messages (an event, the end of the run) are single lines written to a non-blocking pipe: a
server that stops reading makes them fail at once (counted in :attr:`Monitor.lost`), it
never blocks the run. The server runs in its own process (monitor/server.py), so that
neither a busy page nor the GIL can delay the run's pacing loop; it exits when the pipe
closes (the run's process ended, however it ended).
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from pathlib import Path

from monitor.address import Address
from monitor.ring import Ring
from monitor.state import PACER_COLUMNS

#: rows the run's ring holds for a server that falls behind (10 s at 100 Hz)
RING_ROWS = 1024
#: approach samples' ring: its width (time and five values per gimbal) and depth
APPROACH_WIDTH, APPROACH_ROWS = 16, 1024
#: a message line's longest (a pipe write up to PIPE_BUF is atomic: all or nothing)
MAX_MESSAGE = select.PIPE_BUF
#: the server process's longest start-up (s)
START_WAIT_S = 60.0
#: the server's time to exit after the pipe closes, before it is killed (s)
EXIT_WAIT_S = 5.0


class Monitor:
    """The live view of one run, served by a child process on a listening socket.

    Parameters
    ----------
    sock : socket.socket
        Listening (monitor/address.py ``listen``); the server process takes it over.
    address : Address
        Where it listens (for the printed URL).
    meta : dict
        The run's description (monitor/state.py ``RunState``).
    pacer : hardware.realtime.Pacer, optional
        Its overruns, budget and lateness go with each row.
    """

    def __init__(self, sock, address: Address, meta: dict, pacer=None):
        self.address = address
        self.port = sock.getsockname()[1]
        self.pacer = pacer
        self.width = len(PACER_COLUMNS) + len(meta["columns"])
        self.rows = Ring(RING_ROWS, self.width)
        self.approach = Ring(APPROACH_ROWS, APPROACH_WIDTH)
        self._approach_n = 0
        self._approach_columns: tuple[str, ...] | None = None
        self._slot = [0.0] * len(PACER_COLUMNS)
        self.lost = 0  # messages the pipe refused (the server not reading)
        read_fd, self._pipe = os.pipe()
        os.set_blocking(self._pipe, False)
        ready_read, ready_write = os.pipe()
        spec = {"meta": meta, "rows": self.rows.spec(), "approach": self.approach.spec(),
                "pipe": read_fd, "socket": sock.fileno(), "ready": ready_write}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "monitor.server", "--live", json.dumps(spec)],
            pass_fds=(read_fd, sock.fileno(), self.rows.fd, self.approach.fd, ready_write),
            stdin=subprocess.DEVNULL)
        for fd in (read_fd, ready_write):
            os.close(fd)
        sock.close()  # the server's now
        # its start-up (imports) is over before the run starts: it must not compete with
        # the run's first paced steps for the CPU
        with os.fdopen(ready_read, "rb") as ready:
            select.select([ready], [], [], START_WAIT_S)
            if self.process.poll() is not None:
                raise RuntimeError("the monitor's server process ended at start-up "
                                   f"(exit code {self.process.returncode})")

    @property
    def url(self) -> str:
        return self.address.url(self.port)

    # the run's hooks: each returns at once --------------------------------------------

    def observe(self, n: int, t: float, row) -> None:
        """The master's observer (cosim/master.py ``Observer``): row ``n`` at time ``t``."""
        pacer, slot = self.pacer, self._slot
        if pacer is not None:
            slot[0], slot[1], slot[2] = pacer.overruns, pacer.late_overruns, pacer.max_overruns
            slot[3] = pacer.lateness[-1] if pacer.lateness else 0.0
        else:
            slot[0] = slot[1] = slot[2] = slot[3] = float("nan")
        self.rows.write(n, [*slot, *row])

    def approach_sample(self, columns: tuple[str, ...], row: tuple[float, ...]) -> None:
        """The move to the start's observer (fmus/hardware.py ``APPROACH_OBSERVERS``)."""
        if columns != self._approach_columns:
            self._approach_columns = tuple(columns)
            self._send({"type": "approach_columns", "columns": list(columns)})
        values = list(row[:APPROACH_WIDTH]) + [float("nan")] * (APPROACH_WIDTH - len(row))
        self.approach.write(self._approach_n, values)
        self._approach_n += 1

    def event(self, time: float | None, name: str, what: str) -> None:
        """An event or fault as it fires, shown on the page at once: the entry point for the
        master's event engine (``time``: simulated time, s; ``name``: the event's name;
        ``what``: what it did). Never blocks: dropped when the server does not read."""
        self._send({"type": "event", "time": time, "name": str(name)[:200],
                    "what": str(what)[:2000]})

    def _send(self, message: dict) -> None:
        line = (json.dumps(message) + "\n").encode()
        if len(line) > MAX_MESSAGE:
            self.lost += 1
            return
        try:
            os.write(self._pipe, line)
        except (BlockingIOError, BrokenPipeError):
            self.lost += 1

    # the end ------------------------------------------------------------------------------

    def finish(self, out: Path, state: str, error: str | None = None) -> None:
        """The run ended and its files are written: the page shows metrics.json's numbers."""
        self._send({"type": "finish", "out": str(Path(out).resolve()), "state": state,
                    "error": (error or "")[:2000] or None})

    def linger(self, seconds: float, stream=None) -> None:
        """Go on serving the final state for ``seconds`` or until Ctrl-C."""
        stream = stream if stream is not None else sys.stdout
        if seconds <= 0 or self.process.poll() is not None:
            return
        print(f"monitor: serving the final state at {self.url} for {seconds:g} s "
              "(Ctrl-C ends it)", file=stream, flush=True)
        try:
            self.process.wait(timeout=seconds)
        except subprocess.TimeoutExpired:
            pass
        except KeyboardInterrupt:
            print("monitor: stopped", file=stream, flush=True)

    def close(self) -> None:
        """Stop the server (it exits when the pipe closes) and free the rings."""
        try:
            os.close(self._pipe)
        except OSError:
            pass
        try:
            self.process.wait(timeout=EXIT_WAIT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        except KeyboardInterrupt:
            self.process.kill()
            self.process.wait()
        self.rows.close()
        self.approach.close()

