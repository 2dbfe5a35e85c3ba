"""Tests of analysis/: the linear analysis and ``gimbal tune``."""
