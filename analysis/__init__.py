"""Metrics, linear analysis and the closed-loop results of the thesis, in plain Python."""
