"""FMI 2.0 co-simulation FMUs of the set: thin pythonfmu wrappers over ``models`` and
``controllers``. ``fmus.catalog`` declares every FMU; ``build.py`` builds them."""
