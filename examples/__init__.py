"""The example missions (``*.yaml``), installed as the package ``gcs_bezier.examples``.

pyproject.toml maps this folder to that package, so an installed gcs-bezier finds them with
importlib.resources (gcs_bezier/example_missions.py); this file makes it a regular package,
which an editable install can map.
"""
