"""The ``gimbal`` command line."""
