"""MAVLink 2 on the wire: framing of datagrams, the signature check, and
message packing, shared by the harness and the bridge.

pymavlink (its generated ``common`` dialect) packs and unpacks payloads and
checks CRCs. Framing and signing are done here, because pymavlink's parser
keeps a byte stream across datagrams (one truncated datagram can swallow the
next) and records a stream's signing timestamp *before* checking the
signature (one forged packet with a far-future timestamp then locks the
genuine sender out). Here the signature is verified first, as the MAVLink C
library does, and only a verified packet may advance a stream's timestamp.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import time
from collections import Counter
from pathlib import Path as FilePath

os.environ.setdefault("MAVLINK20", "1")  # before anything imports mavutil

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
_SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC
_NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 us units, as the C library


def signing_timestamp_now() -> int:
    """MAVLink signing time: 10 us units since 2015-01-01 UTC."""
    return int((time.time() - _SIGNING_EPOCH) * 100_000)


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key MAVProxy derives from a passphrase (SHA-256)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | FilePath) -> bytes:
    """A key file: 32 raw bytes, 64 hex digits, or a passphrase (one line,
    hashed with SHA-256 as MAVProxy's ``signing key PASSPHRASE``)."""
    path = FilePath(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{path}: cannot read the signing key: {error.strerror}") from None
    if len(data) == 32:
        return data
    text = data.decode("utf-8", errors="strict").strip() if data else ""
    if not text:
        raise ValueError(f"{path}: the signing key file is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return key_from_passphrase(text)


class Signing:
    """One end's signing state: its secret key, its outgoing link id and
    timestamp, and the last timestamp of every incoming (system, component,
    link) stream. ``verify`` returns None for an accepted frame or the reason
    it is rejected: 'unsigned', 'bad_signature', 'replay', 'stale'."""

    def __init__(self, key: bytes, link_id: int = 0, allow_unsigned: bool = False):
        if len(key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
        self.key = bytes(key)
        self.link_id = link_id
        self.allow_unsigned = allow_unsigned
        self.timestamp = signing_timestamp_now()
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0

    def verify(self, frame: bytes, sysid: int, compid: int) -> str | None:
        if frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
            if self.allow_unsigned:
                return None
            return self._reject("unsigned")
        link_id = frame[-13]
        tstamp = int.from_bytes(frame[-12:-6], "little")
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        # The signature first: nothing from an unverified frame is trusted.
        if not hmac.compare_digest(expected, frame[-6:]):
            return self._reject("bad_signature")
        stream = (sysid, compid, link_id)
        last = self.streams.get(stream)
        if last is None:
            if tstamp + _NEW_STREAM_WINDOW < self.timestamp:
                return self._reject("stale")
        elif tstamp <= last:
            return self._reject("replay")
        self.streams[stream] = tstamp
        if tstamp > self.timestamp:
            self.timestamp = tstamp
        self.accepted += 1
        return None

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    def next_timestamp(self) -> int:
        """Timestamp for the next outgoing frame: never behind the clock,
        strictly increasing."""
        self.timestamp = max(self.timestamp + 1, signing_timestamp_now())
        return self.timestamp


class Packer:
    """Packs messages from one system/component (its own sequence number),
    signed with ``signing`` when given."""

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None):
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = signing
        if signing is not None:
            self.mav.signing.secret_key = signing.key
            self.mav.signing.link_id = signing.link_id
            self.mav.signing.sign_outgoing = True

    def pack(self, msg) -> bytes:
        if self.signing is not None:
            self.mav.signing.timestamp = self.signing.next_timestamp()
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data


class Decoder:
    """Splits a datagram into MAVLink frames, checks each (length, CRC,
    signature) and decodes the good ones. ``stats`` counts every frame and
    every problem; ``bad_datagrams`` counts datagrams with at least one
    problem (bytes outside a frame, a truncated, corrupt, unknown or
    rejected frame). With ``wanted``, frames of other message ids are
    skipped without being checked (a ground station that reads few kinds)."""

    def __init__(self, signing: Signing | None = None, wanted: set[int] | None = None):
        self.mav = mavlink2.MAVLink(None)  # no key: signatures are checked here, first
        self.signing = signing
        self.wanted = wanted  # message ids to decode; others are skipped unread (None: all)
        self.stats: Counter[str] = Counter()
        self.bad_datagrams = 0
        self.datagrams = 0

    def decode(self, data: bytes) -> list:
        self.datagrams += 1
        out = []
        bad = False
        i, n = 0, len(data)
        while i < n:
            magic = data[i]
            if magic == MAGIC_V2:
                if n - i < 12:
                    self.stats["truncated"] += 1
                    bad = True
                    break
                mlen, iflags = data[i + 1], data[i + 2]
                total = 12 + mlen + (SIGNATURE_LEN if iflags & IFLAG_SIGNED else 0)
                if iflags & ~IFLAG_SIGNED:
                    self.stats["bad_flags"] += 1
                    bad = True
                    i += 1
                    continue
                sysid, compid = data[i + 5], data[i + 6]
                msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            elif magic == MAGIC_V1:
                if n - i < 8:
                    self.stats["truncated"] += 1
                    bad = True
                    break
                mlen = data[i + 1]
                total = 8 + mlen
                sysid, compid, msgid = data[i + 3], data[i + 4], data[i + 5]
            else:
                self.stats["junk_bytes"] += 1
                bad = True
                i += 1
                continue
            if i + total > n:
                self.stats["truncated"] += 1
                bad = True
                break
            if self.wanted is not None and msgid not in self.wanted:
                self.stats["skipped"] += 1
                i += total
                continue
            frame = data[i:i + total]
            msgtype = mavlink2.mavlink_map.get(msgid)
            if msgtype is None:
                self.stats["unknown_id"] += 1
                bad = True
                i += total
                continue
            if mlen > msgtype.unpacker.size:
                self.stats["bad_length"] += 1
                bad = True
                i += 1
                continue
            try:
                msg = self.mav.decode(bytearray(frame))
            except mavlink2.MAVError as error:
                self.stats["bad_crc" if "CRC" in str(error) else "bad_frame"] += 1
                bad = True
                i += 1  # resynchronise on the next magic byte
                continue
            except Exception:  # pymavlink raising something else on garbage
                self.stats["bad_frame"] += 1
                bad = True
                i += 1
                continue
            i += total
            if self.signing is not None:
                reason = self.signing.verify(frame, sysid, compid)
                if reason is not None:
                    self.stats[f"rejected_{reason}"] += 1
                    bad = True
                    continue
            self.stats["ok"] += 1
            out.append(msg)
        if bad:
            self.bad_datagrams += 1
        return out
