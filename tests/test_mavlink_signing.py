"""MAVLink 2 signing: the signature is verified before the timestamp is
trusted, so a forged far-future packet cannot lock out the genuine sender."""

import time

import pytest

from dcdc.mavlink.wire import Decoder, Packer, Signing, key_from_passphrase, load_key
from mavharness import command, gcs, wait_msg

KEY = key_from_passphrase("swarm")
WRONG = key_from_passphrase("intruder")


def _arm(packer):
    return packer.pack(packer.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))


def _forged_future(sender_signing_key=WRONG):
    forger = Signing(sender_signing_key)
    forger.timestamp += 10**12  # about 4 months ahead
    packer = Packer(255, 190, forger)
    return _arm(packer)


def test_genuine_wrong_unsigned_replay():
    receiver = Decoder(Signing(KEY))
    genuine = Packer(255, 190, Signing(KEY))
    first = _arm(genuine)
    assert len(receiver.decode(first)) == 1
    assert receiver.decode(first) == []                   # replayed
    assert receiver.decode(_arm(Packer(255, 190))) == []  # unsigned
    assert receiver.decode(_arm(Packer(255, 190, Signing(WRONG)))) == []
    assert len(receiver.decode(_arm(genuine))) == 1
    assert receiver.stats["rejected_replay"] == 1
    assert receiver.stats["rejected_unsigned"] == 1
    assert receiver.stats["rejected_bad_signature"] == 1


def test_forged_future_timestamp_does_not_lock_out_the_genuine_sender():
    receiver = Decoder(Signing(KEY))
    genuine = Packer(255, 190, Signing(KEY))
    assert len(receiver.decode(_arm(genuine))) == 1
    assert receiver.decode(_forged_future()) == []
    assert receiver.stats["rejected_bad_signature"] == 1
    assert len(receiver.decode(_arm(genuine))) == 1  # still accepted


def test_pymavlink_alone_would_be_locked_out():
    """The pitfall the harness avoids, shown on pymavlink's own decoder."""
    from dcdc.mavlink.wire import mavlink2

    victim = mavlink2.MAVLink(None)
    victim.signing.secret_key = KEY
    victim.signing.timestamp = Signing(KEY).timestamp
    genuine = Packer(255, 190, Signing(KEY))
    victim.decode(bytearray(_arm(genuine)))
    try:
        victim.decode(bytearray(_forged_future()))
    except mavlink2.MAVError:
        pass
    try:
        victim.decode(bytearray(_arm(genuine)))
    except mavlink2.MAVError:
        return  # locked out, as documented in the reference notes
    pytest.skip("this pymavlink version checks the signature first")


def test_key_files(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    hexed = tmp_path / "hex.key"
    hexed.write_text(KEY.hex() + "\n")
    phrase = tmp_path / "phrase.key"
    phrase.write_text("swarm\n")
    assert load_key(raw) == load_key(hexed) == load_key(phrase) == KEY
    (tmp_path / "empty.key").write_text("")
    with pytest.raises(ValueError, match="empty"):
        load_key(tmp_path / "empty.key")
    with pytest.raises(ValueError, match="cannot read"):
        load_key(tmp_path / "missing.key")


def test_signed_harness_rejects_and_counts_and_is_not_locked_out(sitl):
    running, port = sitl(vehicles=1, signing_key=KEY)
    conn = gcs(port)
    assert wait_msg(conn, "HEARTBEAT") is not None  # the vehicle signs: pymavlink without a key reads it
    # Unsigned: no ACK.
    assert command(conn, 1, 400, 1, timeout=0.7) is None
    # A forged packet with a far-future timestamp, then the genuine sender.
    conn.write(_forged_future())
    conn.setup_signing(KEY, sign_outgoing=True)
    ack = command(conn, 1, 400, 1)
    assert ack is not None and ack.result == 0
    decode = running.harness.report()["decode"]
    assert decode["rejected_unsigned"] >= 1
    assert decode["rejected_bad_signature"] == 1
    # A replay of a genuine packet is rejected.
    replay = Packer(255, 190, Signing(KEY))
    data = _arm(replay)
    conn.write(data)
    conn.write(data)
    time.sleep(0.3)
    assert running.harness.report()["decode"].get("rejected_replay", 0) >= 1
