"""Device drivers: the only code of hilnav that talks to hardware (smbus2, pyserial).

Public API::

    from drivers.mpu6050 import MPU6050   # MPU6050(bus, address=0x68, ...).read() -> [ImuSample] since the last read
    from drivers.ms5611 import MS5611     # MS5611(bus, address=0x77, osr=4096).read() -> BaroSample; start()/poll(now)
    from drivers.nmea import parse        # parse(line: str | bytes) -> sentence or None; never raises
    from drivers.gps import GpsReceiver   # GpsReceiver(port, baudrate=...).read_fix(timeout_s) -> GpsFix | None
    from drivers.i2c import DeviceError   # what the I2C drivers raise (names device, bus and address)
    from drivers.bus import open_bus      # smbus2.SMBus for /dev/i2c-N, with an actionable OSError

Dependency direction (ARCHITECTURE.md): this package imports smbus2, pyserial, numpy and
``hilnav.samples`` only; never ``sim`` or ``hilnav.nav``.
"""
