"""Fitting dry and wet parameters to images: unknowns and bounds, one ``FitProblem`` (its
public residual) behind ``fit`` and ``fit_batch``, solvers, one compiled step per call,
standard errors, batched fits and the photo calibration.

The names of ``_LAZY`` (optimistix's solvers and the drivers of its protocol) are imported
on first use: ``fit`` with the default solver (``lm``, driven from the host) loads no
optimistix, whose import is a noticeable part of a short ``jaxfur fit`` (README).
"""

from .._lazy import reexport as _reexport
from ._batch import BatchFitResult as BatchFitResult
from ._batch import fit_batch as fit_batch
from ._calibrate import Calibration as Calibration
from ._calibrate import calibrate as calibrate
from ._fit import compile_fit as compile_fit
from ._fit import fit as fit
from ._kept import keeping_programs as keeping_programs
from ._lm import SOLVERS as SOLVERS
from ._prior import Prior as Prior
from ._problem import FitProblem as FitProblem
from ._residuals import SPACES as SPACES
from ._residuals import image_residual as image_residual
from ._residuals import stack_views as stack_views
from ._result import FitResult as FitResult
from ._unknowns import DEFAULT_FREE as DEFAULT_FREE
from ._unknowns import FreeSetError as FreeSetError
from ._unknowns import Unknown as Unknown
from ._unknowns import default_free as default_free
from ._unknowns import unknowns as unknowns

# name -> the module it is re-exported from, on first use (tests/test_api.py reads this)
_LAZY = {
    "Adam": "_solvers",
    "LevenbergMarquardt": "_solvers",
    "run_steps": "_stepping",
    "run_steps_batched": "_stepping",
}


def __getattr__(name: str):
    return _reexport(globals(), _LAZY, name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
