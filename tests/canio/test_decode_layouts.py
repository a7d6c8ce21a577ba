"""DbcDecoder through configured node layouts: what is encoded through a layout decodes back,
and the raw payloads are what cantools reads for the same signals."""

from __future__ import annotations

from pathlib import Path

import cantools
import numpy as np
import pytest

from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.config import load_config
from tests.canio.layout_dbcs import LAYOUTS, Layout

BY_NAME = {lay.name: lay for lay in LAYOUTS}


def _decoder(layout: Layout, tmp_path: Path) -> tuple[DbcDecoder, dict[str, str]]:
    can = load_config(layout.write(tmp_path)).can
    roles = ("axle", "bogie", "body")
    return DbcDecoder.for_config(can), {p.node(r): p.layout(r).message for p in can.positions for r in roles}


@pytest.mark.parametrize("name", sorted(BY_NAME))
def test_what_a_layout_encodes_decodes_back(name: str, tmp_path: Path) -> None:
    dec, messages = _decoder(BY_NAME[name], tmp_path)
    db = cantools.database.load_file(str(tmp_path / "nodes.dbc"))
    assert isinstance(db, cantools.database.can.Database)
    rng = np.random.default_rng(1)
    frames = []
    want = {}
    for node, message in messages.items():
        spec = dec.node_spec(node)
        k, n = spec.samples_per_frame, 50
        value = np.round(rng.uniform(-5, 5, (n, k)), 2)
        counter = np.arange(n) + 3
        status = np.arange(n) % 4 if spec.status is not None else np.zeros(n, np.int64)
        data = dec.encode(node, value, counter, status)
        msg = db.get_message_by_name(message)
        raw = msg.decode(data[0][:msg.length].tobytes(), decode_choices=False)
        assert isinstance(raw, dict)
        assert raw[spec.values[0]] == pytest.approx(value[0, 0], abs=0.0021)  # within half the coarsest factor
        if spec.status is not None and spec.status_bits == (4, 5):
            assert raw[spec.status] == ((status[0] & 1) << 4) | ((status[0] >> 1 & 1) << 5)
        frames.append(FrameBatch(np.arange(n) * 0.005, np.full(n, msg.frame_id, np.uint32),
                                 np.full(n, msg.is_extended_frame, bool), np.full(n, msg.length, np.uint8), data))
        want[node] = (value, counter, status, spec)
    out = dec.decode(FrameBatch.concat(frames), InputStats())
    assert set(out.samples) == set(messages)
    for node, (value, counter, status, spec) in want.items():
        sb = out.samples[node]
        assert np.allclose(sb.value.reshape(value.shape), value, atol=0.0021)
        assert sb.status.tolist() == status.tolist()
        if spec.counter_modulus:
            assert sb.counter.tolist() == (counter % spec.counter_modulus).tolist()
            assert sb.counter_modulus == spec.counter_modulus
        else:
            assert sb.counter_modulus == 0


def test_a_multiplexed_message_feeds_each_role_its_own_page(tmp_path: Path) -> None:
    dec, messages = _decoder(BY_NAME["multiplexed_one_message"], tmp_path)
    assert sorted(messages) == ["ACCEL_MUX[1]", "ACCEL_MUX[2]", "ACCEL_MUX[3]"]
    assert dec.node_spec("ACCEL_MUX[2]").values == ("AccelZ_bogie",)
    assert dec.value_limits()["ACCEL_MUX[3]"] == (-16.384, 16.3835)
