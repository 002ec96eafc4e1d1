"""Analysis of trajectories against the paper's theorems.

- :mod:`.lyapunov`: the Lyapunov function V of eq. (12)-(15), its rate (20),
  the passivity balance (23) along sampled runs;
- :mod:`.continuous`: the continuous-time closed loop with the law (11),
  integrated by scipy's Radau, to which the discrete controller converges;
- :mod:`.certificate`: ``verify`` -- the checks of Theorems 1 and 2 on a
  scenario, with their applicability, over a ladder of sample periods.
"""

from .certificate import VerifyReport, verify
from .continuous import continuous_closed_loop
from .lyapunov import Gains, fit_order, identity_defect, lyapunov_terms, passivity_balance

__all__ = ["Gains", "lyapunov_terms", "identity_defect", "passivity_balance", "fit_order",
           "continuous_closed_loop", "verify", "VerifyReport"]
