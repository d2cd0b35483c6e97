"""The ``[mavlink]`` table: identity, links, signing and stream rates of the MAVLink 2 component.

Loaded with :func:`hilnav.configload.from_mapping`; every default below is the documentation of its
key. Identity rules and rate advice: shared/reference/mavlink.md §0-§1.
"""

from __future__ import annotations

import dataclasses
import hashlib
import ipaddress
import os
import re
from dataclasses import dataclass, field
from typing import Literal

#: MAV_COMP_ID_ONBOARD_COMPUTER, the component id of a companion computer beside an autopilot
COMP_ID_ONBOARD = 191
#: MAV_COMP_ID_AUTOPILOT1: a ground station only makes a vehicle of component 1 (QGC, mavlink.md §1)
COMP_ID_BENCH = 1

#: a stream cannot go out faster than the daemon ticks the component (50-100 Hz, ARCHITECTURE.md)
MAX_STREAM_HZ = 100.0
#: the slowest stream that is on (0 = off): one message every 10 s. It bounds the output grid's search
#: (streams.grid_hz looks at MAX_STREAM_HZ / fastest multiples at most: 1000), whatever rates are set
MIN_STREAM_HZ = 0.1
#: heartbeat bounds: peers drop a component after 4-5 missed beats (mavlink.md §1), so it cannot be off
MIN_HEARTBEAT_HZ = 0.2
MAX_HEARTBEAT_HZ = 10.0

#: the rate of the autopilot streams (ODOMETRY, VISION_POSITION_ESTIMATE) of a profile when its rate is 0 (auto):
#: ArduPilot's and PX4's external-navigation buffers are sized for 30 Hz vision systems
PROFILE_NAV_HZ = 30.0
PROFILES = ("gcs", "ardupilot", "px4")
#: a key file written by `hilnav keygen`: 64 hex digits and a newline
SIGNING_KEY_FILE_CHARS = 65
#: systemd `LoadCredential=hilnav-signing-key:PATH` puts the key here: "credential:NAME" names it
CREDENTIAL_PREFIX = "credential:"
#: what --print-config shows instead of a secret (and refuses when read back, so a redacted dump can
#: never silently become a config with another key)
REDACTED = "<redacted>"
SECRET_KEYS = ("signing_key_hex", "signing_passphrase")


def redact_secrets(mavlink_table: dict[str, object]) -> dict[str, object]:
    """The ``[mavlink]`` table of a dump with its secrets replaced by :data:`REDACTED`."""
    return {k: (REDACTED if k in SECRET_KEYS and v else v) for k, v in mavlink_table.items()}

_UDP_RE = re.compile(r"^(udpout|udpin|udpbcast):([^:\s]+):(\d{1,5})$")
_SERIAL_RE = re.compile(r"^(/dev/[^,\s]+|COM\d+)(?:,(\d+))?$")


@dataclass(frozen=True)
class StreamRates:
    """Rate in Hz of each stream; 0 = off. All are also parameters (``SR_*_HZ``) and can be changed live
    with MAV_CMD_SET_MESSAGE_INTERVAL."""

    heartbeat: float = 1.0
    sys_status: float = 1.0
    altitude: float = 20.0
    local_position_ned: float = 20.0
    # 0 = auto: 30 Hz with profile "ardupilot" (ardupilot_message "odometry") or "px4", off with "gcs"
    odometry: float = 0.0
    estimator_status: float = 2.0
    # VISION_POSITION_ESTIMATE #102 (ArduPilot's older external-navigation message); 0 = auto: 30 Hz with
    # profile = "ardupilot" and ardupilot_message = "vision_position_estimate", off otherwise
    vision_position_estimate: float = 0.0
    named_value_float: float = 2.0
    # 0 here means "auto": 5 Hz in the bench identity (they drive a ground station's HUD), off otherwise
    global_position_int: float = 0.0
    vfr_hud: float = 0.0
    scaled_pressure: float = 0.0
    highres_imu: float = 0.0
    gps_raw_int: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_rate_hz(f.name, getattr(self, f.name))


def check_rate_hz(stream: str, hz: float) -> None:
    """Raise ValueError unless ``hz`` is a usable rate for ``stream`` (one rule for config, params and
    MAV_CMD_SET_MESSAGE_INTERVAL)."""
    if not hz == hz:  # NaN compares unequal to itself
        raise ValueError(f"rate of stream '{stream}' is NaN; give a number of Hz (0 = off)")
    if stream == "heartbeat":
        if not MIN_HEARTBEAT_HZ <= hz <= MAX_HEARTBEAT_HZ:
            raise ValueError(
                f"heartbeat rate {hz} Hz is outside {MIN_HEARTBEAT_HZ}..{MAX_HEARTBEAT_HZ} Hz; "
                "ground stations drop a component whose heartbeat stops"
            )
        return
    if not (hz == 0.0 or MIN_STREAM_HZ <= hz <= MAX_STREAM_HZ):
        raise ValueError(f"rate of stream '{stream}' is {hz} Hz; give 0 (off) or {MIN_STREAM_HZ} to "
                         f"{MAX_STREAM_HZ} Hz")


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    """ "HOST:PORT" -> (address, port); ValueError naming ``what`` otherwise."""
    host, _, port = text.rpartition(":")
    try:
        ipaddress.ip_address(host)
        number = int(port)
    except ValueError:
        raise ValueError(f"{what} entry {text!r} is not ADDRESS:PORT such as '192.168.1.10:14550'") from None
    if not 1 <= number <= 65535:
        raise ValueError(f"{what} entry {text!r}: port {number} is outside 1..65535")
    return host, number


def key_file_path(spec: str) -> str:
    """The path of ``signing_key_file``: a path, or "credential:NAME" under $CREDENTIALS_DIRECTORY."""
    if spec.startswith(CREDENTIAL_PREFIX):
        cred_dir = os.environ.get("CREDENTIALS_DIRECTORY")
        if not cred_dir:
            raise ValueError(f"signing_key_file {spec!r}: $CREDENTIALS_DIRECTORY is not set; run under systemd "
                             "with LoadCredential= (systemd/hilnav.service) or give the key file's path")
        return os.path.join(cred_dir, spec[len(CREDENTIAL_PREFIX):])
    return spec


def read_key_file(spec: str) -> bytes:
    """The 32-byte key in a file written by `hilnav keygen`; refused when others may read it."""
    path = key_file_path(spec)
    try:
        st = os.stat(path)
        with open(path, encoding="ascii") as fh:
            text = fh.read(SIGNING_KEY_FILE_CHARS + 1).strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"signing_key_file {path}: cannot read it ({exc}); create it with `hilnav keygen`") from None
    if st.st_mode & 0o007:
        raise ValueError(f"signing_key_file {path} is readable by others (mode {st.st_mode & 0o777:o}); "
                         f"chmod 0600 {path} (or 0640 with the service's group)")
    if not re.fullmatch(r"[0-9a-fA-F]{64}", text):
        raise ValueError(f"signing_key_file {path} does not hold 64 hex digits; write it with `hilnav keygen`")
    return bytes.fromhex(text)


def parse_link_url(url: str) -> tuple[str, str, int]:
    """Split a link URL into (kind, host-or-device, port-or-baud); ValueError names what is accepted.

    kinds: ``udpout:HOST:PORT`` (send at once), ``udpin:ADDR:PORT`` (answer peers heard),
    ``udpbcast:ADDR:PORT`` and ``serial`` (``/dev/ttyAMA0,921600``; baud 115200 when omitted).
    """
    m = _UDP_RE.match(url)
    if m:
        port = int(m.group(3))
        if not 1 <= port <= 65535:
            raise ValueError(f"link '{url}': UDP port {port} is outside 1..65535")
        host = m.group(2)
        if re.fullmatch(r"[0-9.]+", host):  # numeric: must be an IPv4 address (999.1.1.1 never resolves)
            try:
                ipaddress.IPv4Address(host)
            except ValueError:
                raise ValueError(f"link '{url}': {host!r} is not an IPv4 address") from None
        return m.group(1), host, port
    m = _SERIAL_RE.match(url)
    if m:
        baud = int(m.group(2)) if m.group(2) else 115200
        if baud <= 0:
            raise ValueError(f"link '{url}': baud rate must be positive")
        return "serial", m.group(1), baud
    raise ValueError(
        f"link '{url}' is not understood; use udpout:HOST:PORT, udpin:ADDR:PORT, udpbcast:ADDR:PORT "
        "or a serial device such as /dev/ttyAMA0,921600"
    )


@dataclass(frozen=True)
class MavlinkConfig:
    """Identity, links and signing of the component (reference/mavlink.md §0).

    ``identity = "onboard"``: the vehicle's system id, component 191, MAV_TYPE_ONBOARD_CONTROLLER — the
    right thing beside an autopilot. ``identity = "bench"``: component 1, MAV_TYPE_GENERIC, so that a
    ground station shows a vehicle on a desk with no autopilot; never use it beside an autopilot.
    """

    system_id: int = 1
    identity: Literal["onboard", "bench"] = "onboard"
    # 0 = derived from the identity (191 onboard, 1 bench)
    component_id: int = 0
    outputs: list[str] = field(default_factory=lambda: ["udpout:127.0.0.1:14550"])
    # 32-byte MAVLink 2 signing key as 64 hex digits, or a passphrase whose SHA-256 is the key (as MAVProxy)
    signing_key_hex: str = ""
    signing_passphrase: str = ""
    # a key file written by `hilnav keygen` (64 hex digits), or "credential:NAME" for the file systemd's
    # LoadCredential=NAME:PATH puts in $CREDENTIALS_DIRECTORY (readable by the service only)
    signing_key_file: str = ""
    # who consumes the height: "gcs" (ground stations: ALTITUDE, LOCAL_POSITION_NED), "ardupilot" or "px4"
    # (ODOMETRY at 30 Hz in the form that autopilot's external-navigation input accepts; docs/service.md)
    profile: Literal["gcs", "ardupilot", "px4"] = "gcs"
    # with profile "ardupilot": "odometry" (ODOMETRY #331, VISO_TYPE = 1) or "vision_position_estimate" (#102)
    ardupilot_message: Literal["odometry", "vision_position_estimate"] = "odometry"
    # where the signing timestamp and ODOMETRY's reset_counter are kept across restarts; "" = $STATE_DIRECTORY
    # when systemd sets it (StateDirectory=hilnav), else nothing is kept (a desk simulation)
    state_dir: str = ""
    # udpin links: senders (addresses or networks, e.g. "192.168.1.0/24") whose datagrams are read at all;
    # empty = any sender. Others are dropped unread and counted (peer_refused)
    allow_from: list[str] = field(default_factory=list)
    # udpin links: ground stations ("HOST:PORT") that get the streams from the start and are never evicted
    ground_stations: list[str] = field(default_factory=list)
    # run without a signing key on a board (not --sim) on purpose: anyone on a link can then change every
    # parameter and stream. Without it, a board with no key refuses to start (`hilnav keygen` makes one)
    insecure: bool = False
    rates: StreamRates = field(default_factory=StreamRates)

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 254:
            raise ValueError(
                f"system_id {self.system_id} is outside 1..254 (255 is a ground station's); "
                "use the autopilot's system id"
            )
        if self.identity not in ("onboard", "bench"):
            raise ValueError(f"identity {self.identity!r}: use 'onboard' or 'bench'")
        if self.component_id == 0:
            derived = COMP_ID_BENCH if self.identity == "bench" else COMP_ID_ONBOARD
            object.__setattr__(self, "component_id", derived)
        if not 1 <= self.component_id <= 255:
            raise ValueError(f"component_id {self.component_id} is outside 1..255 (0 is not a valid source)")
        if not self.outputs:
            raise ValueError("outputs is empty; give at least one link, e.g. ['udpout:127.0.0.1:14550']")
        for url in self.outputs:
            parse_link_url(url)
        if len(set(self.outputs)) != len(self.outputs):
            raise ValueError("outputs lists the same link twice")
        for k in SECRET_KEYS:
            if getattr(self, k) == REDACTED:
                raise ValueError(f"{k} reads {REDACTED!r} (a --print-config dump): put the secret back, or use "
                                 "signing_key_file (hilnav keygen)")
        given = [k for k in ("signing_key_hex", "signing_passphrase", "signing_key_file") if getattr(self, k)]
        if len(given) > 1:
            raise ValueError(f"give one of signing_key_hex, signing_passphrase, signing_key_file, not both "
                             f"{' and '.join(given)}")
        if self.profile not in PROFILES:
            raise ValueError(f"profile {self.profile!r}: use one of {', '.join(PROFILES)}")
        if self.ardupilot_message not in ("odometry", "vision_position_estimate"):
            raise ValueError(
                f"ardupilot_message {self.ardupilot_message!r}: use 'odometry' or 'vision_position_estimate'"
            )
        for net in self.allow_from:
            try:
                network = ipaddress.ip_network(net, strict=False)
            except ValueError:
                raise ValueError(f"allow_from entry {net!r} is not an IPv4 address or network such as "
                                 "'192.168.1.10' or '192.168.1.0/24'") from None
            if network.version != 4:
                raise ValueError(f"allow_from entry {net!r} is IPv6; the udpin links are IPv4 (AF_INET) and "
                                 "would refuse every sender: give IPv4 addresses such as '127.0.0.1'")
        for gs in self.ground_stations:
            host, _ = parse_host_port(gs, "ground_stations")
            if ipaddress.ip_address(host).version != 4:
                raise ValueError(f"ground_stations entry {gs!r} is IPv6; the udpin links are IPv4 (AF_INET)")
        if self.signing_key_hex and not re.fullmatch(r"[0-9a-fA-F]{64}", self.signing_key_hex):
            raise ValueError("signing_key_hex must be exactly 64 hex digits (a 32-byte key)")
        if self.signing_passphrase and not self.signing_passphrase.isascii():
            raise ValueError("signing_passphrase must be ASCII (MAVProxy hashes its ASCII bytes)")

    @property
    def signing_key(self) -> bytes | None:
        """The 32-byte signing key, or None when signing is off (ValueError: a key file that cannot be used)."""
        if self.signing_key_file:
            return read_key_file(self.signing_key_file)
        if self.signing_key_hex:
            return bytes.fromhex(self.signing_key_hex)
        if self.signing_passphrase:
            # MAVProxy's `signing setup PASSPHRASE` key: SHA-256 of the ASCII passphrase
            return hashlib.sha256(self.signing_passphrase.encode("ascii")).digest()
        return None
