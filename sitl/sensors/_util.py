"""Small shared helpers of the sensor models (random-generator plumbing)."""

from __future__ import annotations

import numpy as np

#: what a sensor accepts as its random source
RngLike = np.random.Generator | int | np.random.SeedSequence


def as_generator(rng: RngLike) -> np.random.Generator:
    """A numpy Generator from a Generator (returned as is), an int seed or a SeedSequence."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)
