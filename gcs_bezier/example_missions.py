"""The example missions, found with :mod:`importlib.resources`.

They live in the top-level ``examples/`` folder of the source tree, which pyproject.toml
installs as the package ``gcs_bezier.examples``: an installed wheel carries them as package
data, and an editable install maps that package onto the folder itself.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from .errors import GcsBezierError

__all__ = ["PACKAGE", "ExamplesMissing", "example", "examples_dir"]

#: the resource package of the example missions
PACKAGE = "gcs_bezier.examples"


class ExamplesMissing(GcsBezierError):
    """The example missions are not installed (or not as files on disk)."""


def examples_dir() -> Path:
    """The folder holding the example missions (``*.yaml``) of the installed package."""
    try:
        root = resources.files(PACKAGE)
    except ModuleNotFoundError:
        raise ExamplesMissing(
            f"the example missions are not installed (no package {PACKAGE}): install gcs-bezier "
            "(pip install -e . in a source tree), or give a mission file"
        ) from None
    if not isinstance(root, Path):  # a zip import: the files have no path of their own
        raise ExamplesMissing(f"the example missions ({root}) are not files on disk")
    return root


def example(name: str) -> Path:
    """The example mission ``name`` (``swap16`` or ``swap16.yaml``); it may not exist."""
    return examples_dir() / (name if name.endswith(".yaml") else f"{name}.yaml")
