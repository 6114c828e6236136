"""jbr: design and operation engine for Jiggle Bed Reactors.

The physics (MODEL.md) runs in a compiled C++/Eigen RK4 kernel (``jbr._core``);
this package owns validation, units, results, sweeps, fitting and plots.

>>> import jbr
>>> tr = jbr.simulate(jbr.Params(p_feed=jbr.psig(30)))
>>> jbr.metrics(tr).a_mix  # doctest: +SKIP
"""

from __future__ import annotations

try:
    from . import _core  # noqa: F401 - fail here, with the hint below, if it is not built
except ImportError as exc:  # pragma: no cover - only without a build
    raise ImportError(
        "jbr's compiled kernel jbr._core could not be imported "
        f"({exc}). Did you build it with `pip install .`?"
    ) from exc

from . import discrepancy, measure, mixing, plot
from ._examples import example_data
from ._version import __version__
from .discrepancy import Diagnosis, diagnose
from .fitting import FitResult, fit
from .map_html import map_report
from .measure import Measurement, read_measurement, read_measurements
from .metrics import A_MIX_GOOD, Metrics, metrics
from .observe import Observation
from .opmap import operating_map, operation_table, recommended
from .params import EFFECTS, Params, psig, to_psig
from .rigdesign import design
from .simulate import BatchResult, SimulationError, Trajectory, simulate, simulate_batch
from .sweep import sweep

__all__ = [
    "__version__",
    "A_MIX_GOOD",
    "BatchResult",
    "Diagnosis",
    "EFFECTS",
    "example_data",
    "FitResult",
    "Observation",
    "Measurement",
    "Metrics",
    "Params",
    "SimulationError",
    "Trajectory",
    "design",
    "diagnose",
    "discrepancy",
    "fit",
    "measure",
    "metrics",
    "mixing",
    "operating_map",
    "operation_table",
    "recommended",
    "map_report",
    "plot",
    "psig",
    "read_measurement",
    "read_measurements",
    "simulate",
    "simulate_batch",
    "sweep",
    "to_psig",
]
