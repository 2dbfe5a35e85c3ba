"""Studies of the control loop in plain Python, above the models and the controllers: the
linear analysis, the direct closed-loop simulation, the results tables of the thesis and the
tuning of the controllers (``gimbal tune``) with its report."""
