"""Coefficient export for embedded targets: C99 that compiles clean and matches the runtime.

The functional core is :func:`export_c` (coefficients in → C text out, with the guard rails'
measurements); :mod:`fcsitl.export.build` compiles and runs the generated self-test (the edge),
and ``fcsitl export`` (:mod:`fcsitl.cli.export`) writes the files. See ``docs/export.md``.
"""

from .api import PRECISIONS, REALIZATIONS, ExportedController, controller_names, export_c, export_one
from .cgen import c_identifier_problem, c_literal
from .check import TOL_FREQ, TOL_U, Accuracy, TestSequence, reference_sequence
from .errors import ExportError
from .realize import SS_FORMS

__all__ = [
    "PRECISIONS",
    "REALIZATIONS",
    "SS_FORMS",
    "TOL_FREQ",
    "TOL_U",
    "Accuracy",
    "ExportError",
    "ExportedController",
    "TestSequence",
    "c_identifier_problem",
    "c_literal",
    "controller_names",
    "export_c",
    "export_one",
    "reference_sequence",
]
