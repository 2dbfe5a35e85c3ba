"""Tests of cli/: the command line's refusals, exit codes, help and generated reference."""
