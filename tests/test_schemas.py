from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmdock.schemas import export
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode, encode
from swarmdock.schemas.errors import DecodeError, KeyError_
from swarmdock.schemas.keys import CATALOGUE, Keys, dock_from_key

from .conftest import fuzz_examples

STAMP = {"sender_id": "apad1/test", "capture_ns": 1, "publish_ns": 2}


def test_committed_json_schemas_match_the_models() -> None:
    assert export.drift() == [], "run `swarmdock schemas --write` and commit"


def test_every_model_has_a_schema_file_and_is_self_contained() -> None:
    for model in m.ALL_MESSAGES:
        doc = json.loads((export.JSON_DIR / f"{model.__name__}.json").read_text())
        assert doc["additionalProperties"] is False
        assert {"schema_version", "sender_id", "capture_ns", "publish_ns"} <= set(
            doc["required"]
        ) | set(doc["properties"])


def test_keys_are_built_from_validated_ids() -> None:
    k = Keys("swarmdock", "apad1")
    assert k.charge_status(3) == "swarmdock/apad/apad1/dock/3/charge"
    assert k.alive("fusion") == "swarmdock/@alive/apad1/fusion"
    assert dock_from_key(k.latch_cmd(2)) == 2
    for bad in ("a/b", "*", "**", "x y", "", "$x", "a" * 65):
        with pytest.raises(KeyError_):
            Keys("swarmdock", bad)
    with pytest.raises(KeyError_):
        k.charge_status(4)
    with pytest.raises(KeyError_):
        k.docking_request("m/*")


def test_catalogue_documents_every_key_family() -> None:
    keys = {spec.key for spec in CATALOGUE}
    assert len(keys) == len(CATALOGUE)
    assert any("detection/nn" in key for key in keys)


def test_roundtrip_and_strictness() -> None:
    t = m.Track(**STAMP, valid=True, ex_norm=0.5, ey_norm=-0.2, sources=[m.DetectionSource.HUE])
    assert decode(m.Track, encode(t)) == t
    doc = json.loads(encode(t))
    with pytest.raises(DecodeError, match="bogus: Extra inputs"):
        decode(m.Track, json.dumps({**doc, "bogus": 1}))
    with pytest.raises(DecodeError, match="ex_norm"):
        decode(m.Track, json.dumps({**doc, "ex_norm": 1.5}))
    with pytest.raises(DecodeError, match="capture_ns"):
        decode(m.Track, json.dumps({k: v for k, v in doc.items() if k != "capture_ns"}))
    with pytest.raises(DecodeError):
        decode(m.Track, json.dumps({**doc, "ex_norm": math.nan}).replace("NaN", "NaN"))
    with pytest.raises(DecodeError, match="schema_version"):
        decode(m.Track, json.dumps({**doc, "schema_version": 2}))
    with pytest.raises(DecodeError, match="UTF-8"):
        decode(m.Track, b"\xff\xfe")
    with pytest.raises(DecodeError, match="empty"):
        decode(m.Track, b"")


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=20,
)


@settings(
    max_examples=fuzz_examples(60), suppress_health_check=[HealthCheck.too_slow], deadline=None
)
@given(model=st.sampled_from(m.ALL_MESSAGES), raw=st.binary(max_size=200))
def test_random_bytes_are_rejected_with_a_reason(model: type[m.Message], raw: bytes) -> None:
    try:
        msg = decode(model, raw)
    except DecodeError as exc:
        assert exc.reason and model.__name__ in str(exc)
    else:  # nothing but a fully valid message ever gets through
        assert decode(model, encode(msg)) == msg
        assert msg.sender_id and msg.schema_version == 1


@pytest.mark.parametrize(
    "raw", [b"\x00", b"{", b"[]", b"null", b"1", b'"x"', b"{}", b'{"schema_version": 1}']
)
def test_garbage_is_rejected(raw: bytes) -> None:
    for model in m.ALL_MESSAGES:
        with pytest.raises(DecodeError):
            decode(model, raw)


@settings(
    max_examples=fuzz_examples(150), suppress_health_check=[HealthCheck.too_slow], deadline=None
)
@given(model=st.sampled_from(m.ALL_MESSAGES), value=json_values, keep=st.booleans())
def test_random_json_is_rejected_or_valid(
    model: type[m.Message], value: object, keep: bool
) -> None:
    if keep and isinstance(value, dict):
        value = {**STAMP, **value}
    try:
        msg = decode(model, json.dumps(value))
    except DecodeError as exc:
        assert exc.reason
    else:  # whatever got through is a fully valid message
        assert decode(model, encode(msg)) == msg


def test_a_stamp_beyond_int64_is_refused_by_name() -> None:
    ok = m.Heartbeat(**STAMP, service="hue", seq=1, state=m.ServiceState.RUNNING)
    forged = json.loads(encode(ok))
    forged["capture_ns"] = 2**80
    with pytest.raises(DecodeError, match="capture_ns"):
        decode(m.Heartbeat, json.dumps(forged).encode())
    assert decode(m.Heartbeat, encode(ok)) == ok
