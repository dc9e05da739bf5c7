"""Executors: the strategies that run a prepared batch's ILC iterations, behind one
interface (:class:`Executor`: ``run(batch, state, ctx) -> Outcome``).

- :class:`Lockstep`: one trial per call of the whole batch, on one device or sharded.
- :class:`Pipelined`: P consecutive trials per call, one device.
- :class:`RunQueue`: a worker per device, each run its own loop by an inner executor.
- :class:`Streaming`: a queue of runs through a few fixed widths of lanes, a run
  leaving its lane when it stops and a pending run taking it.
- :class:`SubBatches`: a batch larger than memory, sub-batch after sub-batch by an
  inner executor.

:func:`jilc.engine.planner.plan` chooses and configures one for a batch.
"""

from .base import Context as Context
from .base import Executor as Executor
from .base import Outcome as Outcome
from .lockstep import Lockstep as Lockstep
from .pipelined import Pipelined as Pipelined
from .runqueue import RunQueue as RunQueue
from .subbatches import SubBatches as SubBatches
from .streaming import Streaming as Streaming
from .streaming import Usage as Usage
