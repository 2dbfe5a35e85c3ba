"""Tests of firmware/: its wire layer in C, its device behaviour, link faults, ``gimbal
emulate --firmware`` and hardware runs against its builds."""
