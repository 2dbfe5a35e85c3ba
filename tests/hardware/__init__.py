"""Tests of hardware/: the protocol, the link, the virtual gimbal, the move to the start
and hardware-in-the-loop runs against ``gimbal emulate``."""
