"""Tests of cosim/: the master, scenarios, events and faults, criteria and reports, the
SSP export and sweeps."""
