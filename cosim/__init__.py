"""Co-simulation of the FMU set: scenario files, the fmpy-based master and its reports."""
