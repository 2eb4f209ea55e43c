"""``odfdist coordinator``: hands out the run's configuration, contracts the subsystems' estimates,
checks them against the centralized filter and reports.

The coordinator is split along its concerns, each part an object it owns that returns values:

* :mod:`.machine`: the state machine (:class:`Coordinator`, :class:`Phase`), driven by
  ``on_message``, ``on_liveliness`` and ``tick(now)`` behind a small transport;
* :mod:`.steps`: the step assembler (pending steps, contraction x^ = V x~, checkpoints, records);
* :mod:`.check`: where the run is checked against the centralized filter (after the stepping,
  beside it, sampled or not at all) and the after-run check;
* :mod:`.attitude`: an IMU run's attitude (absent for a simulated system);
* :mod:`.queries`: the replies to the services' queries;
* :mod:`.loop`: the process (the Zenoh session, the main loop, the report written at the end);
* :mod:`.motion`: a moving-base run's coordinator instead (the alignment in motion, its ODF gain
  the subsystem processes', checked against the ODF in process).
"""

from .check import CheckKind
from .loop import main, run_coordinator
from .machine import Coordinator, NullDashboard, Phase
from .pacing import NUDGE_S
from .queries import serve_queries

__all__ = ["CheckKind", "Coordinator", "NUDGE_S", "NullDashboard", "Phase", "main", "run_coordinator",
           "serve_queries"]
