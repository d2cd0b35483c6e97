"""Sensor noise identification and gain design from it (issue 8).

* :mod:`hilnav.calib.model` — :class:`NoiseModel`, the ``[nav]`` noise keys as one frozen dataclass;
* :mod:`hilnav.calib.allan` — Allan deviation (allantools) with confidence intervals and the standard
  read-outs (white noise, bias instability, rate random walk), and the white + Gauss–Markov fit;
* :mod:`hilnav.calib.identify` — ``identify_static(samples) -> NoiseReport`` from a static recording;
* :mod:`hilnav.calib.design` — ``design_gains(noise) -> GainDesign``: the steady-state Kalman gains of
  the vertical channel as the loop's C1, C2, C3, their poles and the Dmax-rule outage sets;
* :mod:`hilnav.calib.plot` — the Allan deviation figure (matplotlib, the ``plot`` extra).

``identify`` and ``allan`` need the ``calibrate`` extra (allantools); ``model`` and ``design`` need only
numpy, so ``hilnav gains --from-noise`` works on a bare install.
"""
