"""jbr: design and operation engine for Jiggle Bed Reactors.

The physics (MODEL.md) runs in a compiled C++/Eigen RK4 kernel (``jbr._core``);
this package owns validation, units, results, sweeps, fitting and plots.
"""

from __future__ import annotations

try:
    from . import _core
except ImportError as exc:  # pragma: no cover - only without a build
    raise ImportError(
        "jbr's compiled kernel jbr._core could not be imported "
        f"({exc}). Did you build it with `pip install .`?"
    ) from exc

from .params import EFFECTS, Params, psig, to_psig

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "EFFECTS",
    "Params",
    "psig",
    "to_psig",
]
