"""smactl's shipped defaults (plant, HRNN model, example daemon configs) as package data.

This folder is the repository's config/; it is installed as the package ``smactl_data`` (see
``controller/config/shipped.py`` for why and how).
"""
