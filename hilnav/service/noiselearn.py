"""The service learns its noise model from its own alignment period (issue 13), as replay does from a log.

While the estimator aligns, the samples it is fed are kept (bounded); when it starts navigating, the
baro and GPS noise and the sensor rates are identified from them (``hilnav.calib.fromlog
.nav_from_alignment``: the accelerometer noise stays the config's, since a vehicle at rest shows none of
its in-flight vibration), gains are designed from that noise, and the estimator takes the result live
(``Estimator.reconfigure``). The identification and the design (a Riccati solution per gain set) run
off the event loop: :meth:`AlignmentNoise.job` is what the runtime runs in its executor, pure (it reads
only the samples it was given and a frozen config); :meth:`AlignmentNoise.apply` then hands the result to
the estimator on the loop. Once only: a re-alignment after a fault in flight keeps what was learnt.
``[service] noise = "config"`` (and ``--preset``) keeps the config's noise and gains instead.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hilnav.calib.fromlog import nav_from_alignment
from hilnav.nav import Estimator, NavConfig
from hilnav.samples import BaroSample, GpsFix, ImuSample

log = logging.getLogger("hilnav")

#: the samples kept from the alignment: 60 s (align_timeout_s) at 200 + 50 + 10 Hz
MAX_SAMPLES = 16_000




@dataclass(frozen=True)
class Learnt:
    """What the job found: ``nav`` is ``base`` itself where nothing could be learnt; ``failure`` says why
    the identification raised (then ``notes`` are empty)."""

    base: NavConfig
    nav: NavConfig
    notes: list[str] = field(default_factory=list)
    failure: str = ""


def learn(samples: Sequence[ImuSample | BaroSample | GpsFix], base: NavConfig) -> Learnt:
    """Identify the noise and design the gains (off the loop); never raises."""
    try:
        nav, found = nav_from_alignment(samples, base)
    except Exception as exc:  # identification is an improvement, never a reason to stop navigating
        return Learnt(base, base, failure=f"{type(exc).__name__}: {exc}")
    return Learnt(base, nav, list(found.notes))


def merged_with_changes(learnt: Learnt, current: NavConfig) -> NavConfig:
    """The learnt config on ``current``, the estimator's config when the job is done: a field changed
    while the job ran (a ground station's PARAM_SET) keeps the new value, every field the job changed
    and nobody else did takes the learnt one. ValueError (from NavConfig) when the mix is refused."""
    if current == learnt.base:
        return learnt.nav
    names = [f.name for f in dataclasses.fields(NavConfig)]
    moved = {n for n in names if getattr(current, n) != getattr(learnt.base, n)}
    found = {n: getattr(learnt.nav, n) for n in names if getattr(learnt.nav, n) != getattr(learnt.base, n)}
    kept = sorted(moved & set(found))
    if kept:
        log.info("noise from the alignment: %s changed meanwhile, the new value kept", ", ".join(kept))
    return dataclasses.replace(current, **{n: v for n, v in found.items() if n not in moved})


class AlignmentNoise:
    def __init__(self, nav: NavConfig) -> None:
        self.nav = nav
        self._samples: list[ImuSample | BaroSample | GpsFix] = []
        self.done = False
        self.notes: list[str] = []

    def collect(self, samples: Sequence[ImuSample | BaroSample | GpsFix]) -> None:
        """Keep what the aligning estimator is fed (the newest MAX_SAMPLES)."""
        self._samples.extend(samples)
        if len(self._samples) > MAX_SAMPLES:
            del self._samples[: len(self._samples) - MAX_SAMPLES]

    def job(self, base: NavConfig) -> Callable[[], Learnt]:
        """At alignment, on the loop: the samples kept so far leave with the job (:func:`learn` on them and
        ``base``, the aligned estimator's config); nothing more is collected."""
        self.done = True
        samples, self._samples = self._samples, []
        return lambda: learn(samples, base)

    def apply(self, est: object, learnt: Learnt) -> NavConfig:
        """On the loop: hand the estimator running now (``est``: a new one after a fault meanwhile, or none
        during a back-off) the result; the config in force after it, for the next estimator. Never raises."""
        if learnt.failure:
            self.notes.append(f"noise identification failed ({learnt.failure}); config kept")
            log.warning("%s", self.notes[-1])
            return learnt.base
        self.notes.extend(learnt.notes)
        if learnt.nav is learnt.base:
            log.info("noise from the alignment: nothing to learn (%s); the config's noise and gains kept",
                     "; ".join(learnt.notes) or "too few samples")
            return learnt.base
        target = learnt.nav
        if isinstance(est, Estimator):
            target = merged_with_changes(learnt, est.cfg)
            try:
                est.reconfigure(target)
            except Exception as exc:
                self.notes.append(f"learnt noise refused by the estimator ({exc}); config kept")
                log.warning("%s", self.notes[-1])
                return est.cfg
        learnt_nav = self.nav = target
        log.info("noise from the alignment: baro %.3g m, GPS alt %.3g m; gains C1 %.4g, C2 %.4g, C3 %.4g",
                 learnt_nav.baro_noise_m, learnt_nav.gps_alt_noise_m, learnt_nav.c1, learnt_nav.c2, learnt_nav.c3)
        return learnt_nav


__all__ = ["MAX_SAMPLES", "AlignmentNoise", "Learnt", "learn", "merged_with_changes"]
