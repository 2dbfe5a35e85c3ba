"""Tests of measures/: the thesis's accuracy measures."""
