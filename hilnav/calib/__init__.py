"""Sensor noise identification and gain design from it (issue 8).

* :mod:`hilnav.calib.model` — :func:`load_noise`: the ``[nav]`` noise keys of a file as a
  :class:`~hilnav.nav.noise.NoiseModel` (the noise model and the gain design are pure, in :mod:`hilnav.nav`);
* :mod:`hilnav.calib.allan` — Allan deviation (allantools) with confidence intervals and the standard
  read-outs (white noise, bias instability, rate random walk), and the white + Gauss–Markov fit;
* :mod:`hilnav.calib.identify` — ``identify_static(samples) -> NoiseReport`` from a static recording;
* :mod:`hilnav.calib.fromlog` — the noise of a flight log and the gains designed from it;
* :mod:`hilnav.calib.plot` — the Allan deviation figure (matplotlib, the ``plot`` extra).

The design itself (``design_gains(noise) -> GainDesign``: the steady-state Kalman gains of the vertical
channel as the loop's C1, C2, C3) is pure and lives beside the estimator, in :mod:`hilnav.nav.design`,
so that any config with ``gain_source = "noise"`` is resolved without reaching up into this package.
``identify`` and ``allan`` need the ``calibrate`` extra (allantools); ``model`` needs only numpy, so
``hilnav gains --from-noise`` works on a bare install.
"""
