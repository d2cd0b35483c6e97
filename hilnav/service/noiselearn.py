"""The service learns its noise model from its own alignment period (issue 13), as replay does from a log.

While the estimator aligns, the samples it is fed are kept (bounded); when it starts navigating, the
baro and GPS noise and the sensor rates are identified from them (``hilnav.calib.fromlog
.nav_from_alignment``: the accelerometer noise stays the config's, since a vehicle at rest shows none of
its in-flight vibration), gains are designed from that noise, and the estimator takes the result live
(``Estimator.reconfigure``). Once only: a re-alignment after a fault in flight keeps what was learnt.
``[service] noise = "config"`` (and ``--preset``) keeps the config's noise and gains instead.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from hilnav.calib.fromlog import nav_from_alignment
from hilnav.nav import Estimator, NavConfig

log = logging.getLogger("hilnav")

#: the samples kept from the alignment: 60 s (align_timeout_s) at 200 + 50 + 10 Hz
MAX_SAMPLES = 16_000


class AlignmentNoise:
    def __init__(self, nav: NavConfig) -> None:
        self.nav = nav
        self._samples: list[Any] = []
        self.done = False
        self.notes: list[str] = []

    def collect(self, samples: Sequence[Any]) -> None:
        """Keep what the aligning estimator is fed (the newest MAX_SAMPLES)."""
        self._samples.extend(samples)
        if len(self._samples) > MAX_SAMPLES:
            del self._samples[: len(self._samples) - MAX_SAMPLES]

    def apply(self, est: Estimator) -> NavConfig:
        """Identify, design and hand the estimator the result; the config in force after it (the learnt
        one, or the estimator's own where nothing could be learnt). Never raises into the fusion step."""
        self.done = True
        samples, self._samples = self._samples, []
        try:
            learnt, found = nav_from_alignment(samples, est.cfg)
        except Exception as exc:  # identification is an improvement, never a reason to stop navigating
            self.notes.append(f"noise identification failed ({type(exc).__name__}: {exc}); config kept")
            log.warning("%s", self.notes[-1])
            return est.cfg
        self.notes.extend(found.notes)
        if learnt is est.cfg:
            log.info("noise from the alignment: nothing to learn (%s); the config's noise and gains kept",
                     "; ".join(found.notes) or "too few samples")
            return est.cfg
        try:
            est.reconfigure(learnt)
        except Exception as exc:
            self.notes.append(f"learnt noise refused by the estimator ({exc}); config kept")
            log.warning("%s", self.notes[-1])
            return est.cfg
        self.nav = learnt
        log.info("noise from the alignment: baro %.3g m, GPS alt %.3g m; gains C1 %.4g, C2 %.4g, C3 %.4g",
                 learnt.baro_noise_m, learnt.gps_alt_noise_m, learnt.c1, learnt.c2, learnt.c3)
        return learnt
