"""Tests of controllers/: the control laws of thesis Ch. 4."""
