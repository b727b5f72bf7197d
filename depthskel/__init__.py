"""Shared foundation of the project: the part and joint tables, the camera
model, configuration loading, rig/recording, dataset and skeleton I/O.

``synth``, ``forest`` and ``runtime`` import these; nothing here imports them.
"""

__version__ = "0.1.0"


def version_text(prog: str) -> str:
    """What ``PROG --version`` prints: the command and the package version."""
    return f"{prog} (depthskel) {__version__}"
