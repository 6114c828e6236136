"""The discrepancy workflow (issue 5): where do simulation and measurement disagree,
which missing physical effect (MODEL.md §8) explains it, and how much does adding it
shrink the held-out gap? Entry point: :func:`diagnose` (also ``jbr.diagnose``; the
package has its own name so that the function does not hide it)."""

from .candidates import CANDIDATES, FAMILIES, Candidate
from .localise import Localisation, localise
from .problem import NuisanceProblem
from .workflow import Diagnosis, Step, diagnose

__all__ = ["diagnose", "Diagnosis", "Step", "Localisation", "localise", "CANDIDATES",
           "FAMILIES", "Candidate", "NuisanceProblem"]
