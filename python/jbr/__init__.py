"""jbr: design and operation engine for Jiggle Bed Reactors.

The physics (MODEL.md) runs in a compiled C++/Eigen RK4 kernel (``jbr._core``);
this package owns validation, units, results, sweeps, fitting and plots.

>>> import jbr
>>> tr = jbr.simulate(jbr.Params(p_feed=jbr.psig(30)))
>>> jbr.metrics(tr).a_mix  # doctest: +SKIP
"""

from __future__ import annotations

try:
    from . import _core
except ImportError as exc:  # pragma: no cover - only without a build
    raise ImportError(
        "jbr's compiled kernel jbr._core could not be imported "
        f"({exc}). Did you build it with `pip install .`?"
    ) from exc

from . import plot
from .metrics import A_MIX_GOOD, Metrics, metrics
from .params import EFFECTS, Params, psig, to_psig
from .simulate import BatchResult, SimulationError, Trajectory, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "A_MIX_GOOD",
    "BatchResult",
    "EFFECTS",
    "Metrics",
    "Params",
    "SimulationError",
    "Trajectory",
    "metrics",
    "plot",
    "psig",
    "simulate",
    "simulate_batch",
    "to_psig",
]
