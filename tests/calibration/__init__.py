"""Tests of calibration/ (and of tools/confusion.py's verdict): the data reader, the
calibration on the virtual gimbal and on the independent rig, what it reports."""
