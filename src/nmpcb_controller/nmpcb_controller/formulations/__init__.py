"""The obstacle-avoidance blocks of the controller's OCP, by name.

One file each, one interface (`block.ObstacleBlock`).

This module imports no CasADi, so that the launch files, the `nmpcb` command and the graph
table can list the formulations and their needs without loading the solver; `load(name)`
imports the block itself. To add a formulation, write a module with an `ObstacleBlock` subclass
named `Block` and add its entry here.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Dict


@dataclass(frozen=True)
class Formulation:
    name: str
    title: str                # as the paper names it
    summary: str
    module: str               # holds `Block`, the ObstacleBlock subclass
    # Its constraints couple consecutive stages: fatrop (stage-wise constraints only) cannot take
    # it, so it runs with IPOPT as the paper ran it.
    couples_stages: bool = False


FORMULATIONS: Dict[str, Formulation] = {f.name: f for f in (
    Formulation('mdd1', 'MDD-I', 'point robot (discs along the car) vs convex polygons, dual DCBF (eqs. 13, 24)',
                'nmpcb_controller.formulations.mdd1'),
    Formulation('mdd2', 'MDD-II', "the car's rectangle vs convex polygons, polytope dual DCBF (Thirugnanam 2022)",
                'nmpcb_controller.formulations.mdd2'),
    Formulation('mpc_dcbf', 'MPC-DCBF', 'primal DCBF on a smooth facet distance (eq. 7), the baseline',
                'nmpcb_controller.formulations.mpc_dcbf', couples_stages=True),
)}
NAMES = tuple(FORMULATIONS)
# The solver a formulation that couples stages runs with.
STAGE_COUPLING_SOLVER = 'ipopt_default'


def formulation(name: str) -> Formulation:
    if name not in FORMULATIONS:
        raise ValueError(f'formulation must be one of {NAMES}, got {name!r}')
    return FORMULATIONS[name]


def load(name: str):
    """Return the ObstacleBlock subclass of a formulation."""
    return importlib.import_module(formulation(name).module).Block


def parameter_overrides(name: str) -> dict:
    """Return the controller parameters a formulation needs beside `formulation` itself."""
    extra = {'solver': STAGE_COUPLING_SOLVER} if formulation(name).couples_stages else {}
    return {'formulation': name, **extra}
