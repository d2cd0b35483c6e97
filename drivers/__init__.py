"""Device drivers: the only code of hilnav that talks to hardware (smbus2, pyserial).

Lifecycle of the I2C chip drivers (ArduPilot's probe + backend shape): the constructor checks the
settings and does no I/O; ``start()`` probes and configures the chip (raises DeviceError);
``reinitialise(bus=None)`` does it again, on a reopened bus handle if given, and ``rebind(bus)`` only
moves the driver to a new handle; the counters run on across all of them.

Public API::

    from drivers.mpu6050 import MPU6050   # m = MPU6050(bus, 0x68, ...); m.start(); m.read() -> [ImuSample]
    from drivers.ms5611 import MS5611     # b = MS5611(bus, 0x77, osr=4096); b.start(); b.read() / b.poll(now)
    from drivers.nmea import parse        # parse(line: str | bytes) -> sentence or None; never raises
    from drivers.gps import GpsReceiver   # GpsReceiver(port, baudrate=...).read_fix(timeout_s) -> GpsFix | None
    from drivers.i2c import DeviceError   # what the I2C drivers raise (names device, bus and address)
    from drivers.bus import open_bus      # smbus2.SMBus for /dev/i2c-N, with an actionable OSError

Dependency direction (ARCHITECTURE.md): this package imports smbus2, pyserial, numpy and
``hilnav.samples`` only; never ``sim`` or ``hilnav.nav``.
"""
