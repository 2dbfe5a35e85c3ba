"""Hardware in the loop: the serial protocol, the virtual gimbal device, real-time pacing."""
