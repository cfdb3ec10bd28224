"""Fitting dry and wet parameters to images: unknowns and bounds, one ``FitProblem`` (its
public residual) behind ``fit`` and ``fit_batch``, solvers, one compiled step per call,
standard errors, batched fits and the photo calibration.
"""

from ._batch import BatchFitResult as BatchFitResult
from ._batch import fit_batch as fit_batch
from ._calibrate import Calibration as Calibration
from ._calibrate import calibrate as calibrate
from ._fit import fit as fit
from ._problem import FitProblem as FitProblem
from ._residuals import SPACES as SPACES
from ._residuals import image_residual as image_residual
from ._residuals import stack_views as stack_views
from ._result import FitResult as FitResult
from ._solvers import SOLVERS as SOLVERS
from ._solvers import Adam as Adam
from ._solvers import LevenbergMarquardt as LevenbergMarquardt
from ._stepping import run_steps as run_steps
from ._stepping import run_steps_batched as run_steps_batched
from ._unknowns import DEFAULT_FREE as DEFAULT_FREE
from ._unknowns import FreeSetError as FreeSetError
from ._unknowns import Unknown as Unknown
from ._unknowns import default_free as default_free
from ._unknowns import unknowns as unknowns
