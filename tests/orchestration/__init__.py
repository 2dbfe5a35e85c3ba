"""Tests of orchestration/: the stages of ``gimbal loop`` and its report."""
