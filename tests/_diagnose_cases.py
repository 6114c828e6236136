"""Cases of the discrepancy workflow's CI tier, shared by test_diagnose.py and
test_diagnose_calibration.py (each file computes the diagnoses it uses; a file runs on
one xdist worker, so no diagnosis is computed twice).

Every case comes from the independent reference model (tests/reference_cases.py, not
the jbr kernel) with what the workflow is not told: a transducer lag drawn in 0–4 ms
(the seeds below are chosen so that no case has the 2.5 ms the estimate starts from or
the 2 ms of the old default), per-run camera offsets within ±1 ms, per-transducer
offsets within ±1 kPa, polytropic exponents perturbed within ±2 % (an unmodelled error)
and a drawn tube length (1–4 m, known to the user). Diagnoses are cached per process."""

import functools

import jbr
import reference_cases as rc
from jbr.discrepancy import workflow

#: effect -> (fields, seed, candidates); the seed fixes lag, tube length, offsets and
#: noise. ``None``: the whole library; a list: the effect and its nearest rival (the
#: per-effect cases test the naming of one effect, not the screen; the full-library
#: cases are valve_dead_time, the null and the out-of-library case)
HIDDEN = {
    "cross_leakage": (dict(leak_cross_area=1.5e-6), 2, ["cross_leakage", "rod_leakage"]),
    "rod_leakage": (dict(leak_rod_area=1.5e-6), 5, ["rod_leakage", "cross_leakage"]),
    "valve_dead_time": (dict(valve_dead_time=8e-3), 4, None),
    "coulomb_friction": (dict(coulomb_force=12.0), 9, ["coulomb_friction", "rod_leakage"]),
    "supply_droop": (dict(supply_volume=1.5e-4, supply_area=3e-6), 8,
                     ["supply_droop", "cross_leakage"]),
    "tube_delay": (dict(tube_delay=True), 13, ["tube_delay", "valve_dead_time"]),
}
#: in CI, whole library (the rest are ``slow``: each diagnosis costs about a minute of
#: one core; rod_leakage is named in CI by test_cli_diagnose, on its own)
CI_EFFECTS = ("valve_dead_time",)
NULL_SEED = 3  # lag 0.34 ms: 2.2 ms from where the estimate starts
OOL_SEED = 11
#: CI-sized cases: three operating points (the fewest the cross-validation takes),
#: three cycles each, one round (each test checks one decision)
POINTS = rc.POINTS[:3]
N_CYCLES = 3
SETTINGS = dict(max_effects=1, n_boot=100, progress=False)


@functools.cache
def case(name):
    if name == "null":
        return rc.make_case(None, seed=NULL_SEED, points=POINTS, n_cycles=N_CYCLES)
    if name == "out_of_library":
        # the valve's flow follows ISO 6358 with a critical pressure ratio of 0.2, and
        # the user's model the nozzle law (MODEL.md §3): neither a §8 effect nor one of
        # the constants the workflow refits (two cycles: the misfit, 5x the noise, is
        # not removed by refitting the constants, so every candidate is refitted)
        rig = rc.RIG.replace(flow_law="iso6358", iso_b=0.2)
        return rc.make_case(None, seed=OOL_SEED, rig=rig, points=POINTS, n_cycles=2)
    if name == "exponents":
        # polytropic exponents far from the model's 1.4/1.0/1.2: a calibration error
        rig = rc.RIG.replace(k_in=1.2, k_out=1.2, k_vol=1.4)
        return rc.make_case(None, seed=OOL_SEED, rig=rig, k_error=0.0, points=POINTS,
                            n_cycles=2)
    if name == "convergence":
        # issue 12's user case, shortened: valve dead time at about the 10 ms it had,
        # five operating points; max_nfev below is small so that the nested refit
        # stops short of the optimum, as its 16-minute run did
        return rc.make_case(dict(valve_dead_time=9.98e-3), seed=10, points=rc.POINTS[:5],
                            n_cycles=4)
    fields, seed, _ = HIDDEN[name]
    return rc.make_case(fields, seed=seed, points=POINTS, n_cycles=N_CYCLES)


@functools.cache
def diagnosis(name, **kw):
    runs, base, _ = case(name)
    cands = HIDDEN[name][2] if name in HIDDEN else None
    return jbr.diagnose(runs, base=base, candidates=cands, **{**SETTINGS, **kw})


def _workflow(runs, base):
    """The workflow's state on ``runs`` as jbr.diagnose sets it up by default (the lag
    estimated from workflow.LAG_START, 30 evaluations, 50 bootstrap draws, seed 0)."""
    free = (*jbr.fitting.DEFAULT_FREE, "lag")
    return workflow._Workflow(runs, base, jbr.Observation(lag=workflow.LAG_START), free,
                              None, None, 30, 50, 0, False)
