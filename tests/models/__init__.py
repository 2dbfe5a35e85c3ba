"""Tests of models/: the plants, friction and effects, the flare, parameter files and the
compiled plant's binding."""
