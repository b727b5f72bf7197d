"""Seed ranges that keep training, held-out and test data apart.

Every generator derives its per-shard, per-body and per-image random streams
from one root seed with ``numpy.random.SeedSequence`` keyed by indices, so two
different root seeds give unrelated bodies, poses and views. The ranges below
make sure no evaluation data can share a root seed with training data.
"""

TRAINING_SEED_LIMIT = 1_000_000
"""``synth generate`` datasets use root seeds below this."""

HELDOUT_SEED_MIN = 500_000
"""Held-out datasets (``forest eval``) use root seeds in
[HELDOUT_SEED_MIN, TRAINING_SEED_LIMIT); training sets use seeds below it."""

RECORDING_SEED_MIN = 5_000_000
"""``synth record`` test recordings use root seeds at or above this."""
