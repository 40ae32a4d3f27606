"""MAVLink2 signing for the daemon and `sitl vehicle`: the key file, pymavlink's signing, and what it rejects.

The key is 32 bytes in a file that only its owner may read (mode 0600 or 0400; anything readable by the
group or others is refused): either the 32 raw bytes, or 64 hexadecimal characters (surrounding whitespace
ignored) — e.g. ``python -c "import os; print(os.urandom(32).hex())" > key && chmod 600 key``. The same
file goes to both ends (``[mavlink] signing_key_file`` and ``sitl vehicle --signing-key FILE``; for
ArduPilot, MAVProxy's ``signing setup`` takes a passphrase whose SHA-256 is the key). The key itself never
leaves this module's callers: it is not logged, not kept in the configuration, not printed.

Signing itself is pymavlink's (``mavfile.setup_signing``: outgoing frames signed with the link id and a
10 µs timestamp since 2015; incoming ones checked against the key and each (link id, sysid, compid)
stream's last timestamp). Two additions, both in `guard_signature_check`:

- the reason a frame failed is counted: ``replayed`` (its timestamp is not newer than its stream's last —
  a replay, or a new stream more than a minute behind) or ``bad_signature`` (wrong key or forged);
  unsigned frames surface as BAD_DATA "Invalid signature" without the signed flag (`bad_data_reason`);
- pymavlink records a stream's timestamp *before* it compares the signature, so a single forged frame with a
  far-future timestamp would make every later genuine frame of that stream look replayed; the guard puts the
  stream's previous timestamp back when the check fails.
"""

from __future__ import annotations

import stat
import string
from collections.abc import Callable
from pathlib import Path
from typing import Any

KEY_LEN = 32
SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED
MAGIC_V2 = 0xFD
NEW_STREAM_SLACK = 6000 * 1000  # 10 µs units: pymavlink accepts a new stream at most 60 s behind


class SigningKeyError(ValueError):
    """The key file is missing, readable by others, or not 32 bytes (the message names the file, never the key)."""


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key in ``path`` (raw, or 64 hex characters); `SigningKeyError` otherwise."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"signing key {path}: not a regular file")
    if st.st_mode & 0o077:
        raise SigningKeyError(f"signing key {path}: readable by group/others (mode {stat.S_IMODE(st.st_mode):04o}); "
                              f"chmod 600 {path}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key {path}: {exc.strerror or exc}") from None
    if len(data) == KEY_LEN:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_LEN and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode("ascii"))
    raise SigningKeyError(f"signing key {path}: expected 32 raw bytes or 64 hex characters, got {len(data)} bytes")


def is_signed_frame(buf: bytes | bytearray) -> bool:
    return len(buf) >= 3 and buf[0] == MAGIC_V2 and bool(buf[2] & SIGNED_FLAG)


def bad_data_reason(msg: Any) -> str | None:
    """The rejection reason of a BAD_DATA message: "unsigned" (signing on, frame not signed), None for a signed
    frame that failed its check (`guard_signature_check` counted it already), else "bad_data"."""
    if getattr(msg, "reason", "") == "Invalid signature":
        return None if is_signed_frame(getattr(msg, "data", b"")) else "unsigned"
    return "bad_data"


def guard_signature_check(parser: Any, on_fail: Callable[[str], None]) -> None:
    """Wrap ``parser.check_signature`` (a pymavlink ``MAVLink`` object): count why a frame fails
    (``on_fail("replayed" | "bad_signature")``) and keep a failed frame from moving its stream's timestamp."""
    original = parser.check_signature

    def check_signature(msgbuf, src_system, src_component):
        signing = parser.signing
        key = (msgbuf[-13], src_system, src_component)
        had = key in signing.stream_timestamps
        before = signing.stream_timestamps.get(key)
        ours = signing.timestamp
        ok = original(msgbuf, src_system, src_component)
        if not ok:
            if had:
                signing.stream_timestamps[key] = before
            else:
                signing.stream_timestamps.pop(key, None)
            tlow = int.from_bytes(msgbuf[-12:-6], "little")
            old = tlow <= before if had else tlow + NEW_STREAM_SLACK < ours
            on_fail("replayed" if old else "bad_signature")
        return ok

    parser.check_signature = check_signature


def setup_signing(conn: Any, key: bytes, link_id: int, on_fail: Callable[[str], None],
                  allow_unsigned: Callable[[Any, int], bool] | None = None) -> None:
    """pymavlink signing on connection ``conn`` (sign everything we send; reject unsigned frames unless
    ``allow_unsigned(mav, msg_id)`` says otherwise) with the guarded signature check."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow_unsigned, link_id=int(link_id))
    guard_signature_check(conn.mav, on_fail)

