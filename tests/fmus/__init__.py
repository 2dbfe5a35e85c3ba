"""Tests of fmus/: the pythonfmu and C FMUs, their model descriptions and FMI semantics,
other hosts (libcosim, Ecos, a C host) and the hardware FMU's schedule."""
