"""The estimator's status as typed data (PX4 ekf2's ``estimator_aid_src_*`` messages are the model):
per aiding source what was fused and refused and the last innovation test ratio, and the estimator's
flags and fault counts. :meth:`hilnav.nav.estimator.Estimator.status` builds one; the service judges
the aiding from the change between two (:func:`hilnav.service.publish_gate.aiding_agrees`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class AidSourceStatus:
    """One aiding measurement (baro altitude, GPS altitude, GPS vertical velocity) since navigation began.

    ``fused`` counts the measurements that corrected the state (accepted by the gate, or forced in by a
    re-acquisition), ``rejected`` those the gate refused; ``test_ratio`` is the last one's |innovation|
    over √S, its innovation variance (0 before the first).
    """

    fused: int
    rejected: int
    test_ratio: float


@dataclass(frozen=True, slots=True)
class EstimatorStatus:
    """What the estimator did, at ``t_s`` (the newest IMU time; nan before the first sample)."""

    t_s: float
    navigating: bool
    gps_valid: bool
    degraded: bool
    aligned_by: str  # "static", "forced", "in flight", "reinitialised"; "" while aligning the first time
    baro: AidSourceStatus
    gps_alt: AidSourceStatus
    gps_vel: AidSourceStatus
    gate_resets: int  # a gate re-acquired: the state put on a persistent measurement
    baro_bias_resets: int
    vel_resets: int
    reinits: int  # navigation re-initialised from the aiding (a fault, a runaway state, an IMU gap)
    inputs_rejected: int  # samples refused as not measurements (NavSolution.inputs_rejected)
    repairs: int  # numerical faults repaired (NavSolution.repairs)


__all__ = ["AidSourceStatus", "EstimatorStatus"]
