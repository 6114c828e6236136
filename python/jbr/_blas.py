"""One BLAS thread while jbr fits (``jbr.fit`` and ``jbr.diagnose``: every least-squares
fit of the package runs inside one of them).

A fit's linear algebra is small (Jacobians with a few columns), and the kernel already
runs on every core. OpenBLAS's extra threads only spin between calls and take CPU from
the kernel: a fit of the bundled example data took 20.5 s of CPU with OpenBLAS's
default and 13.6 s with one thread, with the same result to the bit (2-core machine).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


def one_blas_thread(fn: F) -> F:
    """Run ``fn`` with every loaded BLAS library limited to one thread (threadpoolctl),
    restored afterwards; nested calls are fine."""

    @functools.wraps(fn)
    def inner(*args: Any, **kwargs: Any) -> Any:
        import scipy.linalg  # noqa: F401  (scipy's own OpenBLAS: loaded, so it is limited too)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return inner  # type: ignore[return-value]
