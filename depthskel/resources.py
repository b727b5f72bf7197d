"""Where the shipped model and configs are: the checkout, or the installed package's data.

In a checkout they are ``models/`` and ``configs/`` at the repository root.
A wheel (or ``pip install .``) carries copies in ``depthskel/_shipped/``
(see ``setup.py``), so the commands work outside a checkout too.
"""

from __future__ import annotations

from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
SHIPPED = Path(__file__).resolve().parent / "_shipped"
"""Folder of the package-data copies of ``models/`` and ``configs/`` in an installed package."""
SHIPPED_FILES = (
    "models/forest.onnx", "models/forest.report.md", "models/forest.config.toml", "models/frontback.onnx", "configs",
)
"""What is shipped as package data (a folder: its TOML files)."""


def shipped(relative: str) -> Path:
    """The path of a shipped file or folder (``"models/forest.onnx"``, ``"configs/eval/suite.toml"``).

    The checkout's copy when there is one, else the installed package's;
    the checkout's path (for the error message) when neither exists.
    """
    for base in (REPOSITORY, SHIPPED):
        path = base / relative
        if path.exists():
            return path
    return REPOSITORY / relative
