"""Rig design (issue 14): choose cylinder, valve and tubing from a catalogue for a
duty, robust to the empirical parameters a new rig will have. The entry point is
:func:`jbr.design`."""

from __future__ import annotations

from .catalogue import (
                        Catalogue,
                        Cylinder,
                        Design,
                        Tube,
                        Valve,
                        ValveModel,
                        builtin_catalogue,
                        full_opening_area,
                        parse_catalogue,
                        read_catalogue,
                        valve_model,
)
from .evaluation import DEFAULT_UNCERTAINTY, Duty, Search, Uncertainty, design_estimate
from .results import DesignResult
from .stages import design

__all__ = ["design", "design_estimate", "Duty", "Search", "Uncertainty", "DEFAULT_UNCERTAINTY", "DesignResult",
           "Catalogue", "Cylinder", "Tube", "Valve", "ValveModel", "Design",
           "read_catalogue", "parse_catalogue", "builtin_catalogue", "valve_model",
           "full_opening_area"]
