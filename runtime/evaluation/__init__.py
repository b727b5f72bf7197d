"""Evaluation of the runtime against ground truth (Table 1 of the paper).

Not part of the live pipeline: a rig that only tracks imports ``runtime``
and never this subpackage (which may import ``synth`` to render the suite).

- :mod:`.methods`: the pipeline variants compared, as ready-made trackers;
- :mod:`.skeleton_fusion`: the skeleton-level fusion baseline;
- :mod:`.scoring`: matching predictions to ground truth and the error tables;
- :mod:`.report`: Markdown, JSON and PNG reports;
- :mod:`.evaluate`: ``runtime eval`` and ``runtime eval-suite``;
- :mod:`.oracle`: a classifier that knows the true parts (error-floor analysis).
"""
