"""Logs of several buses: frames counted by interface, and one interface selected.

A gateway logging ``candump -l any`` puts every bus in one file; where two buses carry the
same IDs (two cars, a redundant bus) their frames interleave into one confused node. The
readers count the data frames per interface, and ``channel=`` keeps one of them on both
candump paths (the vectorised one and the per-line parser) and on python-can's readers.
"""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from service.canio.candump import iter_candump
from service.canio.frames import FrameBatch, InputStats
from service.canio.logs import format_candump, iter_log
from service.cli import main as cli_main
from service.config import load_config
from service.monitor.replay import replay
from service.sim.recording import RecordingRun, Scenario
from service.sinks.base import MemorySink


def _batch(rng: np.random.Generator, n: int, t0: float) -> FrameBatch:
    aid = rng.integers(0, 0x800, n).astype(np.uint32)
    data = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    return FrameBatch(t0 + np.arange(n) * 1e-3, aid, np.zeros(n, bool), np.full(n, 8, np.uint8), data)


def _read(path: Path, **kw: object) -> tuple[FrameBatch, InputStats]:
    st = InputStats()
    got = list(iter_candump(path, st, **kw))  # type: ignore[arg-type]
    return FrameBatch.concat(got) if got else FrameBatch.empty(), st


@pytest.mark.parametrize("odd", [False, True])
def test_candump_channel_selection_keeps_exactly_that_interfaces_frames(tmp_path: Path, odd: bool) -> None:
    """Interleaved can0/can1 lines of one length (the vectorised path); ``odd`` adds lines
    that only the per-line parser reads (other lengths, a 2-byte payload, a lone line)."""
    rng = np.random.default_rng(5)
    a, b = _batch(rng, 3000, 1.7e9), _batch(rng, 3000, 1.7e9 + 5e-4)
    la = format_candump(a, channel="can0").splitlines(keepends=True)
    lb = format_candump(b, channel="can1").splitlines(keepends=True)
    lines = [x for pair in zip(la, lb, strict=True) for x in pair]
    if odd:
        lines[100:100] = [b"(1700000000.000100) can1 123#0102\n", b"(1700000000.000200)   can0 124#0304\n"]
    log = tmp_path / "two.log"
    log.write_bytes(b"".join(lines))
    both, st = _read(log)
    extra = 1 if odd else 0
    assert st.frames == 6000 + 2 * extra and st.channels == {"can0": 3000 + extra, "can1": 3000 + extra}
    only0, st0 = _read(log, channel="can0", chunk_bytes=1 << 16)
    assert st0.channels == st.channels and st0.skipped == {"other_channel": 3000 + extra}
    assert st0.lines == st0.frames + st0.skipped_total
    keep = np.array([b" can0 " in x for x in lines])
    np.testing.assert_array_equal(only0.arbitration_id, both.arbitration_id[keep])
    np.testing.assert_array_equal(only0.data, both.data[keep])
    np.testing.assert_array_equal(only0.timestamp, both.timestamp[keep])
    none, st_none = _read(log, channel="vcan9")
    assert len(none) == 0 and st_none.skipped == {"other_channel": 6000 + 2 * extra}


def test_python_can_formats_count_and_select_channels_as_their_reader_names_them(tmp_path: Path) -> None:
    log = tmp_path / "two.blf"
    with can.Logger(str(log)) as writer:
        for i in range(200):
            writer.on_message_received(can.Message(timestamp=1.7e9 + i * 1e-3, arbitration_id=0x100 + i % 2,
                                                   is_extended_id=False, data=bytes(8), channel=i % 2))
    st = InputStats()
    got = FrameBatch.concat(list(iter_log(log, st, channel="1")))
    assert dict(st.channels) == {"0": 100, "1": 100}  # python-can numbers BLF channels from 0
    assert set(got.arbitration_id.tolist()) == {0x101} and st.skipped == {"other_channel": 100}


def test_replay_of_two_buses_with_one_id_plan_reads_one_with_channel(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Two cars' buses in one log (the same DBC IDs, other dampers): read as one bus every
    window is invalid; ``--channel`` gives each car's windows as its own log does. ζ2 within
    5e-5, not bit for bit: the reader's chunks hold half as many of the car's frames, and the
    clocks' fits depend on the batches they are fed by up to 1.4e-5 in ζ2 (measured over
    reader chunkings by ``tests/bench/fuzz_inputs.py``); 7e-6 here."""
    config = load_config()
    runs = {}
    for ch, (z, seed) in {"can0": (0.12, 1), "can1": (0.35, 2)}.items():
        sc = Scenario(positions=("1",), zeta2=z, duration_s=100.0, seed=seed, speed_kmh=128.0)
        runs[ch] = FrameBatch.concat(list(RecordingRun(sc).batches()))
        (tmp_path / f"{ch}.log").write_bytes(format_candump(runs[ch], channel=ch))
    merged = sorted(b"".join(format_candump(runs[ch], channel=ch) for ch in runs).splitlines(keepends=True),
                    key=lambda line: float(line[1:line.index(b")")]))
    log = tmp_path / "two.log"
    log.write_bytes(b"".join(merged))
    for ch in runs:
        alone, picked = MemorySink(), MemorySink()
        replay([tmp_path / f"{ch}.log"], config, alone)
        replay([log], config, picked, channel=ch)
        assert [w.status for w in picked.windows] == [w.status for w in alone.windows] and alone.windows
        assert all(w.status != "invalid" for w in picked.windows)
        for x, y in zip(alone.windows, picked.windows, strict=True):
            assert y.zeta2 == pytest.approx(x.zeta2, abs=5e-5)
        assert [a.kind for a in picked.alarms] == [a.kind for a in alone.alarms]
    capsys.readouterr()
    assert cli_main(["replay", str(log)]) == 0
    assert "frames of several channels, read as one bus: 'can0'" in capsys.readouterr().err
    assert cli_main(["replay", str(log), "--channel", "can7"]) == 2
    assert "not one data frame on channel 'can7' (--channel); the log has 'can0'" in capsys.readouterr().err


def test_diagnose_reads_one_channel_of_a_log_of_several_buses(tmp_path: Path) -> None:
    """``diagnose --channel`` loads what the single bus's log gives; a channel the log lacks
    is an InputError naming the channels it has."""
    from service.diagnose.load import load_recording
    from service.errors import InputError

    config = load_config()
    batches = {ch: FrameBatch.concat(list(RecordingRun(Scenario(positions=("1",), duration_s=20.0, seed=k)).batches()))
               for k, ch in enumerate(("can0", "can1"))}
    merged = sorted(b"".join(format_candump(b, channel=ch) for ch, b in batches.items()).splitlines(keepends=True),
                    key=lambda line: float(line[1:line.index(b")")]))
    log, alone = tmp_path / "two.log", tmp_path / "can1.log"
    log.write_bytes(b"".join(merged))
    alone.write_bytes(format_candump(batches["can1"], channel="can1"))
    picked, single = load_recording(log, config, channel="can1"), load_recording(alone, config)
    np.testing.assert_allclose(picked.body, single.body, atol=1e-9)
    with pytest.raises(InputError, match=r"data frames by channel \{'can0': \d+, 'can1': \d+\}"):
        load_recording(log, config, channel="can7")
