import os

# Under xdist every core already runs a worker, so a second BLAS thread per worker only
# spins: OpenBLAS's blas_thread_server took 16 % of a diagnosis worker's CPU time (perf,
# 2 workers on 2 cores). Set before numpy loads (matplotlib imports it below).
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import matplotlib
import pytest
from hypothesis import HealthCheck, settings

matplotlib.use("Agg")

settings.register_profile("ci", deadline=None, max_examples=200,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, max_examples=50)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.fixture
def pin_kernel_rate(monkeypatch):
    """Set the kernel rate the cost estimates use (lane-steps per second per thread,
    `jbr.sweep.lane_steps_per_second`) instead of this machine's measured one, so a test
    of a refusal "it would take hours" does not depend on the machine's speed (on a fast
    machine the measured rate put such a run under the limit, and the test ran it)."""
    import sys

    def pin(rate: float) -> None:
        monkeypatch.setattr(sys.modules["jbr.sweep"], "_measured_rate", [rate])

    return pin
