"""The Dask worker plugins of ``gimbal sweep`` (cli/sweep.py). Dask sets a registered
plugin up on every worker of the cluster and on every worker that joins later (one
restarted after its process died), and pickles it by reference to this module.

Imported only by a sweep: distributed takes most of a second to import, which no other
gimbal command should pay.
"""

from __future__ import annotations

import signal
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

from distributed.diagnostics.plugin import WorkerPlugin

if TYPE_CHECKING:
    from cosim.sweep import Bundle


class UploadPlugin(WorkerPlugin):
    """``--upload``: writes bundles into ``directory`` under the worker's local directory.

    Parameters
    ----------
    packed : list of Bundle
        The scenarios' bundles (:func:`cosim.sweep.bundle`), each written under its key.
    directory : str
        The worker's directory of uploaded bundles, under its local directory.
    """

    def __init__(self, packed: list[Bundle], directory: str):
        self.packed = packed
        self.directory = directory
        # one sweep's own (it unregisters it at the end; the bundles' files are shared)
        self.name = f"{directory}-{uuid.uuid4().hex}"

    def setup(self, worker) -> None:
        for b in self.packed:
            b.write(Path(worker.local_directory) / self.directory / b.key)


class IgnoreCtrlC(WorkerPlugin):
    """A LocalCluster's worker ignores SIGINT: Ctrl-C reaches the terminal's whole process
    group, and the sweep, not each worker, stops them (without a worker's KeyboardInterrupt
    traceback)."""

    name = "gimbal-sweep-ignore-ctrl-c"

    def setup(self, worker) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
