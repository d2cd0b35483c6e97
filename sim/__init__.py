"""Register-level simulators of the MPU-6050, MS5611 and an MTK/u-blox GPS, and the truth they sample.

An independent reading of the datasheets (reference/drivers.md sections 1, 2, 4): nothing here imports
``drivers``, ``hilnav.nav``, smbus2 or pyserial. Modules and their constructors:

- ``sim.clock``: ``VirtualClock(t0=0.0)``, ``ScaledClock(speed)``
- ``sim.i2c``: ``SimBus(clock, bus_number=1, *, rng=None)`` with the smbus2 ``SMBus`` surface; ``Msg``
- ``sim.world``: ``TruthWorld(profile="default3d", seed=0, lat_deg=44.8, lon_deg=20.45, alt0_m=500.0)``,
  ``vertical_profile`` (SPEC section 7), ISA and gravity helpers
- ``sim.errmodels``: ``ImuErrors``/``BaroErrors``/``GpsErrors`` (Table 1 defaults) and their models
- ``sim.faults``: ``I2cFaults``, ``MpuFaults``, ``BaroFaults``, ``GpsFaults``, ``injected_summary``
- ``sim.mpu6050``: ``SimMPU6050(world, clock, *, address=0x68, rng, errors, faults)``
- ``sim.ms5611``: ``SimMS5611(world, clock, *, address=0x77, rng, prom=DS_PROM, errors, faults)``
- ``sim.gps``: ``SimGps(world, clock, *, rng, rate_hz=10, protocol="nmea", errors, faults, link_path=None)``
- ``sim.truthcache``: tabulated/batched truth for running the simulators in real time (``hilnav --sim``)

Typical wiring::

    clock = VirtualClock()
    world = TruthWorld(seed=1)
    bus = SimBus(clock)
    bus.attach(0x68, SimMPU6050(world, clock, rng=np.random.default_rng(2)))
    bus.attach(0x77, SimMS5611(world, clock, rng=np.random.default_rng(3)))
    gps = SimGps(world, clock, rng=np.random.default_rng(4), baud=115200)   # open gps.port_path
"""
