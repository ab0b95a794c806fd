"""The parts of a closed loop, each in its own module, each the one place its piece is built:

- :mod:`~elsync.sim.parts.leader`: the leader's reference, its computed-torque controller and its
  plant;
- :mod:`~elsync.sim.parts.measurement`: the position measurements (eq. 64) with wild points;
- :mod:`~elsync.sim.parts.controller`: the follower's controller (separation, wave filter,
  observer scheme, coordination law, saturation): what ``elsync.deploy`` runs;
- :mod:`~elsync.sim.parts.disturbances`: the current and the force on a follower's plant.

The contract every part keeps (as scipy's ``OdeSolver`` writes its own): a part is built by one
function from

- its piece of the resolved :class:`~elsync.sim.resolve.LoopStructure` (the structure: a part
  branches on nothing else),
- a :class:`Context`: the loop's time symbol, its parameter slots ``P`` and per-step input slots
  ``W``, where the part creates the slots it reads (values are packed by slot name later),
- and the signals it reads, as CasADi symbols or expressions passed by name;

and returns a typed record of what it produces: named expressions, its states (name, size) with
their derivatives, and the recorded signals it contributes. A per-step input is a random stream:
the part declares it with :meth:`Context.stream`, and a run draws exactly the declared streams
(a slot without a stream is an error, never zeros). :mod:`elsync.sim.assemble` connects the
parts by these names.
"""

from elsync.sim.parts.context import STREAMS, Context, record

__all__ = ["STREAMS", "Context", "record"]
