"""``hilnav keygen``: a MAVLink 2 signing key for the board, and what the ground station needs.

The key is the SHA-256 of a random passphrase (as MAVProxy's ``signing setup`` and QGroundControl
derive theirs), written as 64 hex digits to a file nobody else can read: mode 0600, or 0640 for the
service's group with ``--group``. The passphrase is printed once, for the ground station; the file
holds only the key. The unit (systemd/hilnav.service) hands the file to the service with
``LoadCredential=``, so it may stay owned by root; without systemd, ``--owner hilnav`` makes the service
user its owner.

``hilnav keygen --reset-timestamp`` instead resets the signing timestamp kept in the state directory
(``mavlink-state.json``) to this machine's clock, keeping ODOMETRY's reset counter: the way out when a
bad timestamp was persisted (docs/service.md, "Security"). Stop the service first; it keeps its own
value in memory and would write it back.
"""

from __future__ import annotations

import argparse
import grp
import hashlib
import os
import pwd
import secrets
import sys
import time

from hilnav.configload import ConfigError
from hilnav.telemetry.signing import SIGNING_EARLIEST_UNIX_S, signing_timestamp
from hilnav.telemetry.state import PersistentState, state_dir_from

HELP = "write a MAVLink 2 signing key (0600) and print the passphrase for the ground station"
DEFAULT_KEY_PATH = "/etc/hilnav/signing.key"
#: StateDirectory=hilnav of systemd/hilnav.service
DEFAULT_STATE_DIR = "/var/lib/hilnav"
#: 24 random URL-safe characters: 144 bits, more than the ground stations' key entry needs
PASSPHRASE_BYTES = 18


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--output", "-o", default=DEFAULT_KEY_PATH, metavar="PATH",
                   help=f"key file to write (default {DEFAULT_KEY_PATH})")
    p.add_argument("--owner", default=None, metavar="USER[:GROUP]",
                   help="make USER (and GROUP) own the file (needs root); not needed with LoadCredential=")
    p.add_argument("--group", action="store_true", help="mode 0640 (readable by the owning group) instead of 0600")
    p.add_argument("--force", action="store_true", help="replace an existing key file (peers need the new key)")
    p.add_argument("--reset-timestamp", action="store_true",
                   help="write no key: reset the persisted signing timestamp to this machine's clock (stop the "
                   "service first)")
    p.add_argument("--state-dir", default=None, metavar="DIR",
                   help=f"with --reset-timestamp: the state directory ($STATE_DIRECTORY, else {DEFAULT_STATE_DIR})")


def _ids(owner: str) -> tuple[int, int]:
    user, _, group = owner.partition(":")
    try:
        pw = pwd.getpwnam(user)
        gid = grp.getgrnam(group).gr_gid if group else pw.pw_gid
    except KeyError as exc:
        raise ConfigError("--owner", "command line", f"no such user or group {exc}") from None
    return pw.pw_uid, gid


def write_key_file(path: str, key_hex: str, *, mode: int, force: bool, owner: tuple[int, int] | None) -> None:
    """Write ``key_hex`` to ``path`` with ``mode`` from the first byte (never a wider mode in between)."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, mode=0o755, exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        try:
            os.fchmod(fd, mode)  # the umask may have narrowed it further; this is the mode asked for
            if owner is not None:
                os.fchown(fd, *owner)
            os.write(fd, f"{key_hex}\n".encode("ascii"))
            os.fsync(fd)
        finally:
            os.close(fd)
        if force:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)  # atomic, and fails (FileExistsError) when a key is already there
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def reset_timestamp(state_dir: str, wall_s: float) -> int:
    """Set the persisted signing timestamp to ``wall_s``'s (the reset counter kept); the exit status."""
    if wall_s < SIGNING_EARLIEST_UNIX_S:
        print(f"hilnav keygen: this machine's clock reads {time.strftime('%Y-%m-%d', time.gmtime(wall_s))}, "
              "before 2026: set it (date -s, or NTP) first, the timestamp is reset to it", file=sys.stderr)
        return 1
    state = PersistentState.load(state_dir)
    before = state.signing_timestamp
    state.signing_timestamp = signing_timestamp(wall_s)
    if not state.save():
        print(f"hilnav keygen: cannot write {state.path}; run it with sudo or give --state-dir DIR", file=sys.stderr)
        return 1
    if os.geteuid() == 0:  # written by root: the service user (the directory's owner) must still read it
        st = os.stat(state_dir)
        os.chown(state.path, st.st_uid, st.st_gid)
    print(f"signing timestamp in {state.path}: {before} -> {state.signing_timestamp} "
          f"({time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(wall_s))} UTC); start the service again")
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, "reset_timestamp", False):  # callers that build the Namespace by hand omit it
        return reset_timestamp(args.state_dir or state_dir_from("") or DEFAULT_STATE_DIR, time.time())
    owner = _ids(args.owner) if args.owner else None
    passphrase = secrets.token_urlsafe(PASSPHRASE_BYTES)
    key_hex = hashlib.sha256(passphrase.encode("ascii")).hexdigest()
    mode = 0o640 if args.group else 0o600
    try:
        write_key_file(args.output, key_hex, mode=mode, force=args.force, owner=owner)
    except FileExistsError:
        print(f"hilnav keygen: {args.output} exists; pass --force to replace it (every peer then needs the new "
              "passphrase)", file=sys.stderr)
        return 1
    except PermissionError as exc:
        print(f"hilnav keygen: cannot write {args.output}: {exc}; run it with sudo or give --output PATH",
              file=sys.stderr)
        return 1
    print(f"signing key written to {args.output} (mode {mode:o})")
    print()
    print("hilnav config ([mavlink] in /etc/hilnav/hilnav.toml):")
    print('  signing_key_file = "credential:hilnav-signing-key"   # with the unit\'s LoadCredential= (default)')
    print(f'  signing_key_file = "{args.output}"                   # without systemd')
    print()
    print("ground station (shown once; keep it in the station's key store):")
    print(f"  passphrase: {passphrase}")
    print(f"  MAVProxy:   signing setup {passphrase}")
    print("  QGroundControl: Application Settings > MAVLink > Signing: add this passphrase as a key")
    print(f"  pymavlink:  mav.setup_signing(bytes.fromhex('{key_hex}'))")
    return 0
