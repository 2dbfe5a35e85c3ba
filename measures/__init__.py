"""How a run is measured: the thesis's accuracy measures (fit % (3.9), RMS (2.8), moving RMS
(4.3): :mod:`measures.accuracy`) and the measured-data CSV (:mod:`measures.measured_csv`).

The bottom layer: it imports no other package of the project, so that the physics, the
scenario runner, the calibration and the monitor all measure the same way."""
