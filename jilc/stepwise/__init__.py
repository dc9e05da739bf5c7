"""The step-wise API: learning one measured trial at a time, the plant outside
(docs/your-robot.md): :func:`init`, :func:`monitor`, :func:`update`, :func:`export`."""

__all__ = ["init", "monitor", "monitor_function", "update", "export", "Learner", "Report", "Trial",
           "central_differences"]

from .derivatives import central_differences as central_differences
from .learner import Learner as Learner
from .learner import Report as Report
from .learner import export as export
from .learner import init as init
from .learner import monitor as monitor
from .learner import monitor_function as monitor_function
from .learner import update as update
from .trials import Trial as Trial
