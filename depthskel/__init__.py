"""Shared foundation of the project: the part and joint tables, the camera
model, configuration loading, rig/recording, dataset and skeleton I/O.

``synth``, ``forest`` and ``runtime`` import these; nothing here imports them.
"""

__version__ = "0.1.0"
