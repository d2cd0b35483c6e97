"""The estimator: pure numpy/float code, no I/O, no clock, no asyncio (ARCHITECTURE.md).

``Estimator`` consumes samples and returns NavSolutions; ``VerticalChannel`` is its core, also usable
as a numpy batch (the Monte Carlo study); ``gains`` designs and checks the damping loop's coefficients.
"""

from hilnav.nav.config import MODES, NavConfig
from hilnav.nav.estimator import Estimator
from hilnav.nav.gains import Gains, UnstableGains, check_stability
from hilnav.nav.vertical import VerticalChannel

__all__ = ["MODES", "Estimator", "Gains", "NavConfig", "UnstableGains", "VerticalChannel", "check_stability"]
