"""SPD(n) geometry, batched over leading dims and autograd-safe.

See :mod:`forte_torch.spd.functional` for the matrix functions and affine-invariant maps and
:mod:`forte_torch.spd.rank2` for the closed-form exponential used by the estimator.
"""

from forte_torch.spd.functional import (
    SPDCheck,
    check_spd,
    expm,
    invsqrtm,
    is_spd,
    logm,
    spd_dist,
    spd_exp,
    spd_log,
    sqrtm,
    sym,
    sym_funcm,
)
from forte_torch.spd.rank2 import spd_exp_rank2

__all__ = [
    "SPDCheck",
    "check_spd",
    "expm",
    "invsqrtm",
    "is_spd",
    "logm",
    "spd_dist",
    "spd_exp",
    "spd_exp_rank2",
    "spd_log",
    "sqrtm",
    "sym",
    "sym_funcm",
]
