"""The operator's live view of a run (``gimbal run --monitor``) and the viewer of finished
output folders (``gimbal view``): a page served over HTTP with the uPlot charts shipped in
the ``uplot-python`` package (no network needed). docs/monitor.md describes the page, docs/design.md
why it is built this way.

- :mod:`monitor.address`: ``[HOST:]PORT`` and the listening socket (checked before the run);
- :mod:`monitor.ring`: the bounded, drop-oldest shared-memory ring the run writes into;
- :mod:`monitor.feed`: the run's side: the master's observer, the move to the start's
  observer, :meth:`~monitor.feed.Monitor.event`; starts the server process;
- :mod:`monitor.state`: what the page shows, built from the ring or from a folder's files;
- :mod:`monitor.folders`: the output folders ``gimbal view`` reads (run, sweep, calibration,
  tuning);
- :mod:`monitor.server`: the HTTP server (its own process during a run).
"""
