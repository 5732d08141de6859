"""Signatures of the runtime's internal messages without a zenoh session: the exact HMAC, the
verdict on a sample, the secret file's limits (bench/mutation.py, group ``signing``)."""

from __future__ import annotations

import hashlib
import hmac
from types import SimpleNamespace

import pytest

from imfo_runtime.errors import InputError
from imfo_runtime.runtime.bus import MIN_SECRET_BYTES, is_signed_by, read_secret, sign
from imfo_runtime.runtime.freshness import Sealer

SECRET = b"k" * 32


def _sample(key: str, payload: bytes, attachment: bytes | None):
    """What is_signed_by reads of a zenoh.Sample: key_expr, payload and attachment (ZBytes)."""
    def zbytes(data: bytes):
        return SimpleNamespace(to_bytes=lambda: data)
    return SimpleNamespace(key_expr=key, payload=zbytes(payload),
                           attachment=None if attachment is None else zbytes(attachment))


def test_the_signature_is_hmac_sha256_of_key_newline_payload():
    expected = hmac.new(SECRET, b"imfo/r1/state\n{\"a\":1}", hashlib.sha256).digest()
    assert sign(SECRET, "imfo/r1/state", b'{"a":1}') == expected
    assert len(expected) == 32


def test_the_signature_binds_secret_key_and_payload():
    base = sign(SECRET, "k/a", b"x")
    assert sign(b"j" * 32, "k/a", b"x") != base
    assert sign(SECRET, "k/b", b"x") != base
    assert sign(SECRET, "k/a", b"y") != base
    # the separator: key "k/a" with payload "x" is not key "k/a\n" with an empty payload shifted
    assert sign(SECRET, "k/a", b"x") != hmac.new(SECRET, b"k/ax", hashlib.sha256).digest()


def test_a_sample_is_signed_only_with_the_right_attachment():
    payload = b'{"seq": 3}'
    good = Sealer(SECRET, sender="robot").attachment("imfo/r1/x", payload)
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload, good)) is True
    # the bare HMAC proves who wrote it, not when: no longer a signature traffic may carry
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload, sign(SECRET, "imfo/r1/x",
                                                                    payload))) is False
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload, None)) is False
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload, b"")) is False
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload, good[:-1])) is False
    assert is_signed_by(SECRET, _sample("imfo/r1/y", payload, good)) is False
    assert is_signed_by(SECRET, _sample("imfo/r1/x", payload + b" ", good)) is False
    assert is_signed_by(b"o" * 32, _sample("imfo/r1/x", payload, good)) is False


def test_a_secret_of_exactly_the_minimum_length_is_accepted(tmp_path):
    exact = tmp_path / "exact"
    exact.write_bytes(b"\n " + b"s" * MIN_SECRET_BYTES + b" \n")
    assert read_secret(exact) == b"s" * MIN_SECRET_BYTES
    short = tmp_path / "short"
    short.write_bytes(b"s" * (MIN_SECRET_BYTES - 1))
    with pytest.raises(InputError) as info:
        read_secret(short)
    assert str(info.value) == (
        f"--secret-file {str(short)!r}: holds {MIN_SECRET_BYTES - 1} bytes; give at least "
        f"{MIN_SECRET_BYTES} (e.g. `head -c 32 /dev/urandom | base64 > FILE`)")


def test_an_unreadable_secret_file_names_the_reason(tmp_path):
    missing = tmp_path / "missing"
    with pytest.raises(InputError) as info:
        read_secret(missing)
    assert str(info.value) == (f"--secret-file {str(missing)!r}: cannot read it "
                               "(No such file or directory)")
