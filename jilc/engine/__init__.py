"""The batch engine: gains, batch validation, the trial, the executors and their planner,
the run options, run_ilc and its result."""

from .batch import ALGORITHMS as ALGORITHMS
from .batch import DTYPES as DTYPES
from .batch import Batch as Batch
from .batch import default_bounds as default_bounds
from .batch import prepare as prepare
from .certify import Certificate as Certificate
from .certify import certify as certify
from .gains import GAIN_FIELDS as GAIN_FIELDS
from .gains import PAPER_GAINS as PAPER_GAINS
from .gains import Gains as Gains
from .gains import paper_gains as paper_gains
from .gains import stack_gains as stack_gains
from .integrate import rk4_integrate as rk4_integrate
from .integrate import rk4_step as rk4_step
from .iteration import compile_count as compile_count
from .loop import run_ilc as run_ilc
from .memory import check_memory as check_memory
from .memory import memory_estimate as memory_estimate
from .options import RunOptions as RunOptions
from .parallel import use_host_devices as use_host_devices
from .result import IlcResult as IlcResult
from .state import LoopState as LoopState
from .trial import Status as Status
