"""MAVLink 2 on the wire: framing of datagrams, the signature check, and
message packing, shared by the harness and the bridge.

pymavlink (its generated ``common`` dialect) packs and unpacks payloads and
checks CRCs. Framing and signing are done here, because pymavlink's parser
keeps a byte stream across datagrams (one truncated datagram can swallow the
next) and records a stream's signing timestamp *before* checking the
signature (one forged packet with a far-future timestamp then locks the
genuine sender out). Here the signature is verified first, as the MAVLink C
library does, and only a verified packet may advance a stream's timestamp.

Frames are built and checked here too, byte for byte what pymavlink
makes and accepts (tests/test_mavlink_frames.py compares them): pymavlink
computes its CRC one byte at a time in Python and builds a message object
and a header object per frame, which at show scale (a thousand vehicles,
about 200,000 frames per simulated second) was most of a flight's time.
:func:`x25crc` runs at C speed, :meth:`Packer.frame` frames a packed
payload without a message object, :meth:`Packer.frames` frames many
payloads of one message at once (numpy rows, e.g. one stream for every
vehicle), and the :class:`Decoder` checks the CRC itself and unpacks
array-free messages without pymavlink's generic path.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import os
import struct
import time
from collections import Counter
from pathlib import Path as FilePath
from collections import namedtuple
from typing import NamedTuple

os.environ.setdefault("MAVLINK20", "1")  # before anything imports mavutil

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
_SIGNING_EPOCH = 1420070400  # 2015-01-01 00:00:00 UTC
_NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 us units, as the C library


#: Each byte bit-reversed (bytes.translate table).
_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_TAIL = struct.Struct("<BQ")


def x25crc(data: bytes, crc_extra: int | None = None) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, "X.25") of data, then crc_extra.

    MCRF4XX is the bit-reflected form of CRC-16/CCITT with initial value
    0xFFFF, so it is ``binascii.crc_hqx`` (CCITT, unreflected) of the
    bit-reversed bytes, bit-reversed: one pass in C instead of pymavlink's
    loop over the bytes in Python."""
    if crc_extra is not None:
        data = data + bytes((crc_extra,))
    c = binascii.crc_hqx(data.translate(_REVERSED), 0xFFFF)
    return _REVERSED[c >> 8] | _REVERSED[c & 0xFF] << 8


def _payload_only(mav, crc_extra, payload, force_mavlink1=False):
    """Stands in for a message's ``_pack`` so its ``pack`` returns the payload."""
    return payload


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
    signed with ``signing`` when given. The frames are pymavlink's, byte for
    byte (MAVLink 2, trailing zero bytes of the payload trimmed, the
    signature as pymavlink signs)."""

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None):
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)  # for *_encode
        self.sysid, self.compid = sysid, compid
        self.signing = signing
        self.seq = 0

    def pack(self, msg) -> bytes:
        """A pymavlink message object, framed with this sender's next sequence number."""
        msg._pack = _payload_only  # its pack() packs the payload only (see _payload_only)
        try:
            payload = msg.pack(self.mav)
        finally:
            del msg._pack
        cls = type(msg)  # (not msg.id: STATUSTEXT has a field of that name)
        return self.frame(cls.id, cls.crc_extra, payload)

    def frame(self, msgid: int, crc_extra: int, payload: bytes) -> bytes:
        """One frame of a packed payload (the message's full wire layout)."""
        plen = len(payload.rstrip(b"\0")) or 1  # MAVLink 2 trims trailing zeros, keeps one byte
        signing = self.signing
        header = _HEADER_V2.pack(MAGIC_V2, plen, IFLAG_SIGNED if signing else 0, 0, self.seq,
                                 self.sysid, self.compid, msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        frame = header + payload[:plen]
        frame += _CRC.pack(x25crc(frame[1:], crc_extra))
        if signing is not None:
            frame += _SIGN_TAIL.pack(signing.link_id, signing.next_timestamp())[:7]
            frame += hashlib.sha256(signing.key + frame).digest()[:6]
        return frame

    def frames(self, msgid: int, crc_extra: int, payloads: np.ndarray) -> list[bytes]:
        """Frames of (M, size) uint8 payload rows, in order, from this sender."""
        return pack_frames(msgid, crc_extra, payloads, [self], np.zeros(len(payloads), dtype=int))


def pack_frames(msgid: int, crc_extra: int, payloads: np.ndarray, packers, senders) -> list[bytes]:
    """Frames of many payloads of one message at once: row r of the (M,
    size) uint8 `payloads` from ``packers[senders[r]]``, each sender's
    sequence numbers consecutive in row order (as if each row were packed
    in turn with its sender's :meth:`Packer.frame`)."""
    m, size = payloads.shape
    if m == 0:
        return []
    senders = np.asarray(senders)
    # Trailing zeros trimmed: the length is up to the last nonzero byte (at least 1).
    nonzero = payloads != 0
    lengths = np.where(nonzero.any(axis=1), size - np.argmax(nonzero[:, ::-1], axis=1), 1)
    # Sequence numbers: each sender's next, counted on in row order.
    unique, inverse, counts = np.unique(senders, return_inverse=True, return_counts=True)
    order = np.argsort(inverse, kind="stable")
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m) - np.repeat(np.cumsum(counts) - counts, counts)
    sending = [packers[u] for u in unique.tolist()]
    base = np.array([p.seq for p in sending], dtype=np.int64)
    seqs = (base[inverse] + rank) & 0xFF
    for p, c in zip(sending, counts.tolist()):
        p.seq = (p.seq + c) & 0xFF
    signed = [p.signing is not None for p in sending]
    buf = np.zeros((m, 10 + size), dtype=np.uint8)
    buf[:, 0] = MAGIC_V2
    buf[:, 1] = lengths
    buf[:, 4] = seqs
    buf[:, 5] = np.array([p.sysid for p in sending], dtype=np.uint8)[inverse]
    buf[:, 6] = np.array([p.compid for p in sending], dtype=np.uint8)[inverse]
    buf[:, 7], buf[:, 8], buf[:, 9] = msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16
    buf[:, 10:] = payloads
    if any(signed):
        buf[:, 2] = np.where(np.array(signed)[inverse], IFLAG_SIGNED, 0)
    raw = buf.tobytes()
    width = 10 + size
    extra = bytes((crc_extra,))
    out = []
    crc_pack, reverse, crc_hqx = _CRC.pack, _REVERSED, binascii.crc_hqx
    for r, n in enumerate((lengths + 10).tolist()):
        start = r * width
        frame = raw[start:start + n]
        c = crc_hqx((frame[1:] + extra).translate(reverse), 0xFFFF)
        frame += crc_pack(reverse[c >> 8] | reverse[c & 0xFF] << 8)
        out.append(frame)
    if any(signed):
        for r, s in enumerate(senders.tolist()):
            signing = packers[s].signing
            if signing is not None:
                frame = out[r] + _SIGN_TAIL.pack(signing.link_id, signing.next_timestamp())[:7]
                out[r] = frame + hashlib.sha256(signing.key + frame).digest()[:6]
    return out


def payload_dtype(msgtype) -> np.dtype:
    """The numpy dtype of a message's payload as it is on the wire (fields
    in wire order, little-endian, packed), for :func:`pack_frames` rows:
    ``np.zeros(m, payload_dtype(T)).view(np.uint8).reshape(m, -1)``."""
    fmt = msgtype.unpacker.format
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    fields, k = [], 0
    for count, code in _struct_items(fmt.lstrip("<")):
        name = msgtype.ordered_fieldnames[k]
        k += 1
        kind = {"d": "<f8", "f": "<f4", "Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4",
                "H": "<u2", "h": "<i2", "B": "u1", "b": "i1", "s": "S", "c": "S1"}[code]
        if code == "s":
            fields.append((name, f"S{count}"))
        elif count > 1:
            fields.append((name, kind, (count,)))
        else:
            fields.append((name, kind))
    dtype = np.dtype(fields)
    if dtype.itemsize != msgtype.unpacker.size:
        raise ValueError(f"{msgtype.msgname}: payload layout {dtype} is not {fmt}")
    return dtype


def _struct_items(fmt: str):
    count = ""
    for ch in fmt:
        if ch.isdigit():
            count += ch
        else:
            yield int(count or 1), ch
            count = ""


class Decoder:
    """Splits a datagram into MAVLink frames, checks each (length, CRC,
    signature) and decodes the good ones. ``stats`` counts every frame and
    every problem; ``bad_datagrams`` counts datagrams with at least one
    problem (bytes outside a frame, a truncated, corrupt, unknown or
    rejected frame). With ``wanted``, frames of other message ids are
    skipped without being checked (a ground station that reads few kinds).
    Frames of the ids in ``raw`` are checked the same way but handed out
    as :class:`RawFrame` (the payload undecoded), for a reader that decodes
    many of them at once; those in ``light`` as :func:`light_type` records
    (the fields as attributes, no pymavlink object: for the frequent ones)."""

    def __init__(self, signing: Signing | None = None, wanted: set[int] | None = None,
                 raw: frozenset[int] = frozenset(), light: frozenset[int] = frozenset()):
        self.mav = mavlink2.MAVLink(None)  # no key: signatures are checked here, first
        self.signing = signing
        self.wanted = wanted  # message ids to decode; others are skipped unread (None: all)
        self.raw = raw
        self.light = {mid: light_type(mavlink2.mavlink_map[mid]) for mid in light}
        self.raw = frozenset(raw) | frozenset(light)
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
                if msgid in self.raw and magic == MAGIC_V2:
                    msg = self._raw(frame, msgtype, sysid, compid, mlen, total)
                    if msgid in self.light:
                        msg = self.light[msgid].from_raw(msg)
                else:
                    msg = self._decode(frame, msgtype, magic, mlen, total)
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

    def _raw(self, frame: bytes, msgtype, sysid: int, compid: int, mlen: int, total: int):
        end = total - 2 - (SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0)
        crc = frame[end] | frame[end + 1] << 8
        if crc != x25crc(frame[1:end], msgtype.crc_extra) and not mavlink2.MAVLINK_IGNORE_CRC:
            raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {msgtype.id} 0x{crc:04x}")
        return RawFrame(msgtype.id, sysid, compid, frame[10:end])

    def _decode(self, frame: bytes, msgtype, magic: int, mlen: int, total: int):
        """pymavlink's decode of one whole frame: the same message object
        (fields, header, CRC, buffer), with the CRC computed at C speed and,
        for a message without arrays or strings, its fields unpacked here."""
        fast = _FAST_DECODE.get(msgtype.id)
        if magic != MAGIC_V2 or fast is None:
            return self.mav.decode(bytearray(frame))
        sig = SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0
        end = total - 2 - sig
        crc = frame[end] | frame[end + 1] << 8
        if crc != x25crc(frame[1:end], msgtype.crc_extra) and not mavlink2.MAVLINK_IGNORE_CRC:
            raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {msgtype.id} 0x{crc:04x}")
        size, orders = fast
        payload = frame[10:end]
        if mlen < size:
            payload += bytes(size - mlen)
        t = msgtype.unpacker.unpack(payload)
        m = msgtype(*[t[k] for k in orders])
        m._signed = False
        m._msgbuf = bytearray(frame)
        m._payload = frame[6:end]
        m._crc = crc
        m._header = mavlink2.MAVLink_header(msgtype.id, frame[2], frame[3], mlen, frame[4],
                                            frame[5], frame[6])
        return m


class RawFrame(NamedTuple):
    """A checked frame whose payload is left to its reader: ``payload`` as
    received (MAVLink 2 trims trailing zero bytes: pad it to the message's
    size before unpacking)."""
    msgid: int
    sysid: int
    compid: int
    payload: bytes

    def get_msgId(self) -> int:
        return self.msgid

    def get_srcSystem(self) -> int:
        return self.sysid

    def get_srcComponent(self) -> int:
        return self.compid


_LIGHT_TYPES: dict = {}


def light_type(msgtype):
    """A record type for one array-free message: a named tuple of its fields
    (pymavlink's names, in its order) and the sender, with pymavlink's
    ``get_msgId``, ``get_srcSystem``, ``get_srcComponent`` and ``get_type``;
    ``from_raw(RawFrame)`` decodes one. About a fifth of the cost of a
    pymavlink message object."""
    if msgtype.id in _LIGHT_TYPES:
        return _LIGHT_TYPES[msgtype.id]
    if not _fast_decodable(msgtype):
        raise ValueError(f"{msgtype.msgname} has arrays or strings: no light record")
    base = namedtuple(f"Light_{msgtype.msgname}", list(msgtype.fieldnames)
                      + ["mavlink_src_system", "mavlink_src_component"])
    unpack = msgtype.unpacker.unpack
    size = msgtype.unpacker.size
    orders = list(msgtype.orders)

    class Light(base):
        __slots__ = ()
        id = msgtype.id
        msgname = msgtype.msgname

        @classmethod
        def from_raw(cls, raw):
            p = raw.payload
            t = unpack(p if len(p) == size else p.ljust(size, b"\0"))
            return cls._make([t[k] for k in orders] + [raw.sysid, raw.compid])

        def get_msgId(self) -> int:
            return msgtype.id

        def get_type(self) -> str:
            return msgtype.msgname

        def get_srcSystem(self) -> int:
            return self.mavlink_src_system

        def get_srcComponent(self) -> int:
            return self.mavlink_src_component

    Light.__name__ = Light.__qualname__ = base.__name__
    _LIGHT_TYPES[msgtype.id] = Light
    return Light


def _fast_decodable(msgtype) -> bool:
    return (sum(msgtype.lengths) == len(msgtype.lengths)
            and not any(t.startswith("char") for t in msgtype.fieldtypes))


#: message id -> (payload size, field order) for the messages decoded without pymavlink's path.
_FAST_DECODE = {mid: (t.unpacker.size, list(t.orders)) for mid, t in mavlink2.mavlink_map.items()
                if _fast_decodable(t)}
