"""Hypothesis fuzzing of the candump reader and the decoder: no crash, no hang, every line
accounted for, and the vectorised reader agrees with the per-line parser on every line."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.canio.candump import STRICT_REFUSED, classify_line, iter_candump
from service.canio.decode import DbcDecoder
from service.canio.frames import FrameBatch, InputStats
from service.config import DEFAULT_DBC_PATH
from service.errors import LogFormatError

HEX = "0123456789ABCDEFabcdef"
hexs = lambda n: st.text(HEX, min_size=n, max_size=n)  # noqa: E731


@st.composite
def frame_lines(draw: st.DrawFn) -> str:
    sec = draw(st.integers(0, 10**10 - 1))
    usec = draw(st.integers(0, 999_999))
    chan = draw(st.sampled_from(["can0", "can0", "vcan1", "x"]))
    ident = draw(st.one_of(hexs(3), hexs(8), st.sampled_from(
        ["110", "111", "20000080", "7FF", "800", "3FFFFFFF", "40000001"])))
    body = draw(st.one_of(
        st.integers(0, 8).flatmap(lambda k: hexs(2 * k)),
        st.sampled_from(["R", "R3", "#1AABB", "#0", "0102030400000000_E", "11.22.33"]),
        st.integers(0, 64).flatmap(lambda k: hexs(2 * k + 1).map(lambda h: "#" + h)),  # CAN FD
        st.text(HEX + "#.:R_", max_size=20),
    ))
    tail = draw(st.sampled_from(["", "", " R", " T", "\r"]))
    return f"({sec:010d}.{usec:06d}) {chan} {ident}#{body}{tail}"


any_line = st.one_of(
    frame_lines(), frame_lines(), frame_lines(),
    st.sampled_from(["", "# comment", "DROPCOUNT: dropped 2 CAN frames", "  \t"]),
    st.integers(1, 6000).map(lambda k: f"({'9' * k}.{'1' * (6000 - k)}) can0 110#00"),
    st.text(st.characters(codec="latin-1", exclude_characters="\n"), max_size=60),
)


@st.composite
def log_files(draw: st.DrawFn) -> tuple[list[bytes], bool]:
    # long runs of one shape (fast path) interleaved with arbitrary lines (slow path)
    lines: list[str] = []
    for _ in range(draw(st.integers(1, 6))):
        if draw(st.booleans()):
            lines += [draw(frame_lines())] * draw(st.integers(1, 150))
        else:
            lines += draw(st.lists(any_line, max_size=30))
    return [line.encode("latin-1") for line in lines], draw(st.booleans())


_READER_SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                              HealthCheck.too_slow])


@pytest.mark.timeout(120)  # "no hang": the whole run, all examples
@settings(max_examples=50, **_READER_SETTINGS)  # type: ignore[arg-type]
@given(case=log_files(), chunk=st.sampled_from([1024, 1500, 1 << 20]))
def test_reader_accounts_for_every_line_and_agrees_with_line_parser(
        tmp_path: Path, case: tuple[list[bytes], bool], chunk: int) -> None:
    _check_reader(tmp_path, case, chunk)


@pytest.mark.slow
@pytest.mark.timeout(600)
@settings(max_examples=500, **_READER_SETTINGS)  # type: ignore[arg-type]
@given(case=log_files(), chunk=st.sampled_from([1024, 1500, 1 << 20]))
def test_reader_fuzz_thorough(tmp_path: Path, case: tuple[list[bytes], bool], chunk: int) -> None:
    _check_reader(tmp_path, case, chunk)


def _check_reader(tmp_path: Path, case: tuple[list[bytes], bool], chunk: int) -> None:
    lines, terminated = case
    p = tmp_path / "f.log"
    content = b"\n".join(lines) + (b"\n" if terminated else b"")
    p.write_bytes(content)
    stats = InputStats()
    got = list(iter_candump(p, stats, chunk_bytes=chunk))
    lines = content.split(b"\n")
    unterminated = not content.endswith(b"\n") and bool(content)
    if not unterminated:
        lines = lines[:-1]
    n_lines = len(lines)
    assert stats.lines == n_lines == stats.frames + stats.skipped_total
    assert sum(len(b) for b in got) == stats.frames
    # oracle: the per-line parser, line by line
    ref = [classify_line(line) for line in lines[:n_lines]]
    if unterminated and (ref[-1] == "malformed" or not isinstance(ref[-1], str)):
        ref[-1] = "truncated"  # a cut last line is never trusted, even if it parses
    frames = [r for r in ref if not isinstance(r, str)]
    assert stats.frames == len(frames)
    assert dict(stats.skipped) == dict(Counter(r for r in ref if isinstance(r, str)))  # same verdicts
    if frames:
        ts = np.concatenate([b.timestamp for b in got])
        ids = np.concatenate([b.arbitration_id for b in got])
        data = FrameBatch.concat(got).data
        dlc = np.concatenate([b.dlc for b in got])
        np.testing.assert_array_equal(ts, [f.timestamp for f in frames])
        np.testing.assert_array_equal(ids, [f.arbitration_id for f in frames])
        for i, f in enumerate(frames):
            assert data[i, : dlc[i]].tobytes() == f.data
    # strict mode: raises exactly when a refused line exists
    refused = [i for i, r in enumerate(ref) if isinstance(r, str) and r in STRICT_REFUSED]
    last_bad = unterminated and ref[-1] == "truncated"
    try:
        list(iter_candump(p, InputStats(), strict=True, chunk_bytes=chunk))
        assert not refused and not last_bad
    except LogFormatError as exc:
        first = min(refused + ([n_lines - 1] if last_bad else []))
        assert exc.line_number == first + 1


DEC = DbcDecoder.from_file(DEFAULT_DBC_PATH)
IDS = [0x110, 0x111, 0x112, 0x120, 0x142, 0x200, 0x7FF, 0x0, 0x1FFFFFFF]


@pytest.mark.timeout(120)
@settings(max_examples=100, deadline=None)
@given(n=st.integers(0, 300), seed=st.integers(0, 2**32 - 1))
def test_decoder_never_crashes_and_counts_every_frame(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ext = rng.random(n) < 0.1
    aid = np.where(rng.random(n) < 0.8, rng.choice(IDS, n), rng.integers(0, 0x20000000, n))
    aid = np.where(~ext, aid & 0x7FF, aid).astype(np.uint32)
    dlc = rng.integers(0, 9, n).astype(np.uint8)
    batch = FrameBatch(np.sort(rng.uniform(0, 100, n)), aid, ext, dlc,
                       rng.integers(0, 256, (n, 8), dtype=np.uint8))
    stats = InputStats()
    out = DEC.decode(batch, stats)
    used = sum(len(s) for s in out.samples.values()) + (0 if out.speed is None else len(out.speed.timestamp))
    assert used + stats.unknown_ids + stats.short_frames == n
    for s in out.samples.values():
        assert np.all(np.isfinite(s.value)) and np.all((s.counter >= 0) & (s.counter <= 255))



DBC_TEXT = DEFAULT_DBC_PATH.read_text()
DBC_LINES = DBC_TEXT.splitlines()


@st.composite
def mutated_dbcs(draw: st.DrawFn) -> str:
    lines = list(DBC_LINES)
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["drop", "drop_speed", "dup", "edit", "digits"]))
        if op == "drop":
            del lines[i]
        elif op == "drop_speed":
            lines = [x for x in lines if "SG_ Speed" not in x]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "edit" and lines[i]:
            j = draw(st.integers(0, len(lines[i]) - 1))
            lines[i] = lines[i][:j] + draw(st.text(max_size=3)) + lines[i][j + 1:]
        else:  # plausible but odd numbers: lengths, start bits, factors
            lines[i] = lines[i].replace("16|", f"{draw(st.integers(0, 70))}|").replace("0.001", "-0")
    return "\n".join(lines)


@pytest.mark.timeout(120)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=mutated_dbcs(), seed=st.integers(0, 2**32 - 1))
def test_damaged_dbc_is_refused_cleanly_or_decodes_without_crashing(tmp_path: Path, text: str, seed: int) -> None:
    from service.errors import DbcError

    p = tmp_path / "m.dbc"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        dec = DbcDecoder.from_file(p)
    except DbcError:
        return
    rng = np.random.default_rng(seed)
    n = 200
    batch = FrameBatch(np.arange(n, dtype=np.float64), rng.choice(IDS, n).astype(np.uint32) & 0x7FF,
                       np.zeros(n, bool), rng.integers(0, 9, n).astype(np.uint8),
                       rng.integers(0, 256, (n, 8), dtype=np.uint8))
    stats = InputStats()
    out = dec.decode(batch, stats)
    # the expected fate of every frame, from cantools' own view of the damaged DBC
    import cantools

    db = cantools.database.load_file(str(p), database_format="dbc", strict=True)
    by_id = {m.frame_id: m for m in db.messages if not m.is_extended_frame}
    unknown = short = wanted = 0
    for aid, dlc in zip(batch.arbitration_id.tolist(), batch.dlc.tolist()):
        m = by_id.get(aid)
        if m is None:
            unknown += 1
        elif dlc < m.length:
            short += 1
        elif dec.is_sample_message(m.name) or (
                m.name == dec.speed_message and dec.speed_signal in {x.name for x in m.signals}):
            wanted += 1
    used = sum(len(s) for s in out.samples.values()) + (0 if out.speed is None else len(out.speed.timestamp))
    assert (stats.unknown_ids, stats.short_frames) == (unknown, short)
    assert used + stats.decode_errors == wanted
