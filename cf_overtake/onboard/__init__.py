"""The student on board: a shipped attitude-mode student as dependency-free C99.

One job per module:

- :mod:`~cf_overtake.onboard.model`: the student's layers, normaliser and inputs read
  through the safe loader; what cannot fly on board is refused.
- :mod:`~cf_overtake.onboard.codegen`: the C sources (fixed code in ``c/``, the model's
  constants and weights generated).
- :mod:`~cf_overtake.onboard.host`: the host build (gcc, shared library) and its
  :mod:`ctypes` binding.
- :mod:`~cf_overtake.onboard.reference`: the torch student and held-out episodes.
- :mod:`~cf_overtake.onboard.compare`: the host build against the references.
- :mod:`~cf_overtake.onboard.arm`: the Cortex-M4F build, its size;
  :mod:`~cf_overtake.onboard.cycles`: the cycle estimate from its disassembly.
- :mod:`~cf_overtake.onboard.app`: the Crazyflie firmware app around the policy
  (``app/``: an out-of-tree app; ``app/host/``: the firmware's test double).
- :mod:`~cf_overtake.onboard.export`: the export as one call (the script's config).
- :mod:`~cf_overtake.onboard.host_app`: the app built for this machine, run tick by tick
  (the virtual Crazyflie's on-board app); :mod:`~cf_overtake.onboard.flight`: the host's
  side of an on-board flight (target, obstacle packets, land); :mod:`~cf_overtake.onboard.connect`:
  the student and the link of ``fly.py --onboard``.

``python scripts/export_onboard.py --student agents/student_attitude.zip --out DIR``
is the command line; docs/onboard.md the figures.
"""

from cf_overtake.onboard.codegen import export_c
from cf_overtake.onboard.model import OnboardExportError, OnboardModel, load_onboard_model

__all__ = ["OnboardExportError", "OnboardModel", "export_c", "load_onboard_model"]
