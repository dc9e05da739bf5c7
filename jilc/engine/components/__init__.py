"""The components a trial is composed of, one concern each (docs/components.md).

* plant (:mod:`.plant`): the true robot's dynamics and where the disturbance enters (an MJX
  model's: :mod:`.mjx_plant`);
* sensor (:mod:`.sensor`): what the controller, the stop rules and the law see;
* feedback (:mod:`.feedback`): the controller (3.1);
* stop rules (:mod:`.stop_rules`): when a trial stops (none, BEA, CO, and registered ones);
* learning laws (:mod:`.laws`): u_{k+1} from trial k ((3.2), the PD type, gradient,
  norm-optimal (:mod:`.conjugate_gradient`), registered ones; the Q filter of :mod:`.q_filter`).

Each is a small pytree of per-run parameters (batch axis last) plus a static kind
(a frozen dataclass, part of the compiled program's key) whose methods are the
component's code.
"""

from .feedback import ComputedTorque as ComputedTorque
from .feedback import FeedbackParams as FeedbackParams
from .laws import LAWS as LAWS
from .laws import LawParams as LawParams
from .laws import LearningLaw as LearningLaw
from .laws import ModelBasedLaw as ModelBasedLaw
from .laws import ModelBasedParams as ModelBasedParams
from .laws import PDLaw as PDLaw
from .laws import PDParams as PDParams
from .laws import GradientLaw as GradientLaw
from .laws import NormOptimalLaw as NormOptimalLaw
from .laws import register_law as register_law
from .mjx_plant import MjxPlant as MjxPlant
from .plant import PLANTS as PLANTS
from .plant import DisturbanceParams as DisturbanceParams
from .plant import Plant as Plant
from .plant import PlantParams as PlantParams
from .plant import register_plant as register_plant
from .registry import Registry as Registry
from .registry import select as select
from .sensor import ExactSensor as ExactSensor
from .stop_rules import STOP_RULES as STOP_RULES
from .stop_rules import BoundedError as BoundedError
from .stop_rules import ConstrainedOutput as ConstrainedOutput
from .stop_rules import NoStop as NoStop
from .stop_rules import Observation as Observation
from .stop_rules import StopParams as StopParams
from .stop_rules import StopRule as StopRule
from .stop_rules import register_stop_rule as register_stop_rule
