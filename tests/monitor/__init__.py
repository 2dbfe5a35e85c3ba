"""Tests of monitor/: the live view without a browser and its pages in a real one."""
