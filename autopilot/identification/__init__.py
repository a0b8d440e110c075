"""Online identification of the X-Cell's stability and control derivatives (issue 10 item 2).

Pure numpy/scipy, no I/O, no clocks: RBF networks trained by orthogonal least squares on a
moving window, the Delta and Modified Delta Methods, an RLS baseline, 400 -> 50 Hz decimation,
and reference derivatives from the design model's linearisation (:mod:`.reference`). The API
is ID_PROTOCOL §1 (see the names exported below).
"""

from .decimate import Decimator
from .online import (
    METHODS,
    STATUSES,
    WINDOWS,
    DerivativeTable,
    Estimate,
    IdentifierConfig,
    OnlineIdentifier,
)
from .signals import (
    CONTROL_NAMES,
    DERIVATIVE_BY_NAME,
    DERIVATIVES,
    INPUT_NAMES,
    OUTPUT_NAMES,
    DerivativeSpec,
)

__all__ = [
    "CONTROL_NAMES",
    "DERIVATIVES",
    "DERIVATIVE_BY_NAME",
    "INPUT_NAMES",
    "METHODS",
    "OUTPUT_NAMES",
    "STATUSES",
    "WINDOWS",
    "Decimator",
    "DerivativeSpec",
    "DerivativeTable",
    "Estimate",
    "IdentifierConfig",
    "OnlineIdentifier",
]
