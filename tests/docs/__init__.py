"""Tests of docs/*.md: their figures, examples and key lists are what the code does."""
