"""Helpers shared by the test modules (no test module imports another): see
tests/README.md for which module holds what."""
