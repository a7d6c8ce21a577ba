"""Small DBCs of sensor-node layouts other than the CAN contract, their configs, and the
CLI runs that take a layout end to end.

Each layout is one position (axle, bogie, body) written as DBC text and the ``can:``
section that describes it; ``LAYOUTS`` is the matrix ``test_layouts`` runs end to end.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

from service.cli import main as cli_main

DURATION_S = "100"  # one window of 60 s and four hops of 10 s: three windows
SIM = ["--duration", DURATION_S, "--seed", "3", "--noise", "0"]  # noise-free nodes: the same signal for every layout
ZETA2_TOLERANCE = 0.005

HEADER = 'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_: NODE GATEWAY\n\n'
SPEED = 'BO_ 512 VEHICLE_SPEED: 8 NODE\n SG_ Speed : 0|16@1+ (0.01,0) [0|655.35] "km/h" GATEWAY\n\n'
RANGES = {"axle": (0.004, "-131.072|131.068"), "bogie": (0.001, "-32.768|32.767"), "body": (0.0005, "-16.384|16.3835")}
ROLES = ("axle", "bogie", "body")


def _value(name: str, start: int, role: str, mux: str = "") -> str:
    scale, rng = RANGES[role]
    return f' SG_ {name}{mux} : {start}|16@1- ({scale},0) [{rng}] "m/s^2" GATEWAY\n'


def _uint(name: str, start: int, bits: int, mux: str = "") -> str:
    return f' SG_ {name}{mux} : {start}|{bits}@1+ (1,0) [0|{(1 << bits) - 1}] "" GATEWAY\n'


@dataclass(frozen=True)
class Layout:
    """One layout: its DBC text, the ``can:`` YAML body and what it tests."""

    name: str
    dbc: str
    can_yaml: str  # indented under ``can:``, without the dbc key
    sample_rate_hz: float = 200.0

    def write(self, folder: Path, *, sample_rate_hz: float | None = None) -> Path:
        """The DBC and a config beside it (relative DBC path); returns the config file."""
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "nodes.dbc").write_text(self.dbc)
        rate = self.sample_rate_hz if sample_rate_hz is None else sample_rate_hz
        cfg = folder / "dampwatch.yaml"
        cfg.write_text(f"can:\n  dbc: nodes.dbc\n  sample_rate_hz: {rate}\n{self.can_yaml}")
        return cfg


def _messages(body: str) -> str:
    return HEADER + body


def _per_role(make: str) -> str:
    """One message per role, ``make`` formatted with id, role, name."""
    return "".join(make.format(id=272 + i, role=r, name=f"{r.upper()}_ACCEL") for i, r in enumerate(ROLES))


def _positions(role: str) -> str:
    """``can.positions`` with the same mapping for every role; ``role`` formatted with role, name."""
    rows = "".join(f"      {r}: {role.format(role=r, name=f'{r.upper()}_ACCEL')}\n" for r in ROLES)
    return f"  positions:\n    - name: \"1\"\n{rows}"


def _renamed() -> Layout:
    """A value signal with its own name behind a SensorId in byte 0 (the lowest-bit signal):
    its range must not be taken for the value's (every sample read as saturated)."""
    body = "".join(
        f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n" + _uint("SensorId", 0, 8) + _value("AccZ_mps2", 8, r)
        + _uint("Counter", 24, 8) + _uint("Status", 32, 8) + "\n" for i, r in enumerate(ROLES))
    return Layout("renamed_value_sensor_id", _messages(body + SPEED),
                  _positions("{{message: {name}, value: AccZ_mps2, counter: Counter, status: Status}}"))


def _counter(bits: int) -> Layout:
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n" + _value("AccelZ", 0, r) + _uint("Alive", 16, bits)
                   + _uint("Status", 32, 8) + "\n" for i, r in enumerate(ROLES))
    return Layout(f"counter_{bits}bit", _messages(body + SPEED),
                  _positions("{{message: {name}, counter: Alive}}"))


def _bare() -> Layout:
    """No counter, no status, no speed message on the bus."""
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n" + _value("AccelZ", 0, r) + "\n"
                   for i, r in enumerate(ROLES))
    return Layout("no_counter_no_status_no_speed", _messages(body),
                  "  speed_message: null\n" + _positions("{{message: {name}, counter: null, status: null}}"))


def _packed() -> Layout:
    """Four int16 samples a frame, no counter, no status (50 frames/s at 200 Hz)."""
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n"
                   + "".join(_value(f"AccelZ_{j}", 16 * j, r) for j in range(4))
                   + "\n" for i, r in enumerate(ROLES))
    return Layout("packed_4_samples", _messages(body + SPEED), _positions(
        "{{message: {name}, value: [AccelZ_0, AccelZ_1, AccelZ_2, AccelZ_3], counter: null, status: null}}"))


def _packed_counted(counts: str) -> Layout:
    """Three samples a frame and an 8-bit counter of frames or of samples (a multiple of 3
    needs ``counts: frames``: 256 is not a multiple of 3, so samples are counted by 4 here)."""
    k = 3 if counts == "frames" else 2
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n" + "".join(_value(f"A{j}", 16 * j, r) for j in range(k))
                   + _uint("Counter", 48, 8) + "\n" for i, r in enumerate(ROLES))
    values = ", ".join(f"A{j}" for j in range(k))
    return Layout(f"packed_{k}_counting_{counts}", _messages(body + SPEED), _positions(
        f"{{{{message: {{name}}, value: [{values}], counter: Counter, status: null, counts: {counts}}}}}"))


def _multiplexed() -> Layout:
    """One message carrying all three roles, a selector in byte 0 (page 1 axle, 2 bogie, 3 body)."""
    sigs = _uint("Page", 0, 8, " M")
    for page, r in enumerate(ROLES, start=1):
        sigs += _value(f"AccelZ_{r}", 8, r, f" m{page}") + _uint(f"Counter_{r}", 24, 8, f" m{page}") \
            + _uint(f"Status_{r}", 32, 8, f" m{page}")
    rows = "".join(f"      {r}: {{message: ACCEL_MUX, mux: {p}, value: AccelZ_{r}, counter: Counter_{r}, "
                   f"status: Status_{r}}}\n" for p, r in enumerate(ROLES, start=1))
    return Layout("multiplexed_one_message", _messages(f"BO_ 300 ACCEL_MUX: 8 NODE\n{sigs}\n" + SPEED),
                  f"  positions:\n    - name: \"1\"\n{rows}")


def _big_endian_extended() -> Layout:
    """Motorola signals on 29-bit IDs, a custom status bit map."""
    body = "".join(
        f"BO_ {0x80000000 | (0x18FF0000 + i)} {r.upper()}_ACCEL: 8 NODE\n"
        + f' SG_ AccelZ : 7|16@0- ({RANGES[r][0]},0) [{RANGES[r][1]}] "m/s^2" GATEWAY\n'
        + " SG_ Counter : 23|8@0+ (1,0) [0|255] \"\" GATEWAY\n SG_ Status : 31|8@0+ (1,0) [0|255] \"\" GATEWAY\n\n"
        for i, r in enumerate(ROLES))
    return Layout("big_endian_29bit_status_bits", _messages(body + SPEED),
                  _positions("{{message: {name}, saturated_bit: 4, self_test_bit: 5}}"))


# The DBC's frame format attribute: value 14 (StandardCAN_FD) marks a message sent as CAN FD
FD_FORMAT = ('BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG",'
             + ",".join(['"reserved"'] * 10) + ',"StandardCAN_FD","ExtendedCAN_FD";\n'
             'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";\n')


def _fd_64_bytes() -> Layout:
    """A 64-byte CAN FD message: eight int16 samples, a frame counter, spare bytes (25 frames/s)."""
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 64 NODE\n"
                   + "".join(_value(f"AccelZ_{j}", 16 * j, r) for j in range(8))
                   + _uint("Counter", 128, 8) + "\n" for i, r in enumerate(ROLES))
    values = ", ".join(f"AccelZ_{j}" for j in range(8))
    return Layout("fd_64_bytes_8_samples", _messages(body + SPEED), _positions(
        f"{{{{message: {{name}}, value: [{values}], counter: Counter, status: null, counts: frames}}}}"))


def _contract_sent_as_fd() -> Layout:
    """The CAN contract's 8-byte layout, its node messages sent as CAN FD frames."""
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: 8 NODE\n" + _value("AccelZ", 0, r) + _uint("Counter", 16, 8)
                   + _uint("Status", 24, 8) + "\n" for i, r in enumerate(ROLES))
    marks = "".join(f'BA_ "VFrameFormat" BO_ {272 + i} 14;\n' for i in range(len(ROLES)))
    return Layout("contract_sent_as_fd", _messages(body + SPEED + FD_FORMAT + marks), _positions("{name}"))


LAYOUTS: tuple[Layout, ...] = (
    _renamed(), _counter(16), _counter(4), _bare(), _packed(), _packed_counted("frames"),
    _packed_counted("samples"), _multiplexed(), _big_endian_extended(), _fd_64_bytes(), _contract_sent_as_fd(),
)

# Layouts refused at start (exit 2), and what the message must name.
UNCONFIGURED_SAMPLES = Layout(
    "three_samples_one_named",
    _messages(_per_role("BO_ {id} {name}: 8 NODE\n" + "".join(
        f' SG_ AccelZ{s} : {16 * j}|16@1- (0.001,0) [-32.768|32.767] "m/s^2" GATEWAY\n'
        for j, s in enumerate(("", "_1", "_2"))) + _uint("Counter", 48, 8) + _uint("Status", 56, 8) + "\n") + SPEED),
    _positions("{name}"))
NESTED_MUX = Layout(
    "nested_multiplexing",
    _messages("BO_ 300 ACCEL_MUX: 8 NODE\n" + _uint("Page", 0, 8, " M") + _uint("Sub", 8, 8, " m1M")
              + _value("AccelZ", 16, "bogie", " m1") + _uint("Counter", 32, 8, " m1") + _uint("Status", 40, 8, " m1")
              + "\n" + SPEED),
    "  positions:\n    - name: \"1\"\n" + "".join(f"      {r}: {{message: ACCEL_MUX, mux: {p}}}\n"
                                                  for p, r in enumerate(ROLES, start=1)))
REFUSED: tuple[tuple[Layout, str], ...] = (
    (UNCONFIGURED_SAMPLES, "further samples AccelZ_1, AccelZ_2"),
    (NESTED_MUX, "nested or extended multiplexing"),
)


@dataclass(frozen=True)
class Run:
    code: int
    out: str
    err: str

    def records(self) -> list[dict[str, object]]:
        return [json.loads(line) for line in self.out.splitlines() if line.startswith("{")]

    def windows(self) -> list[dict[str, object]]:
        return [r for r in self.records() if "zeta2" in r and "kind" not in r and "nodes" not in r]

    def alarms(self) -> list[dict[str, object]]:
        return [r for r in self.records() if "kind" in r]


def cli(*argv: str) -> Run:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli_main(list(argv))
    return Run(code, out.getvalue(), err.getvalue())


def simulate_and_replay(folder: Path, config: Path | None, replay_config: Path | None = None,
                        *extra: str) -> tuple[Run, Run, Run]:
    """``config --check``, ``simulate`` and ``replay`` (``replay_config`` default ``config``)."""
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "sim.log"
    with_cfg = [] if config is None else ["--config", str(config)]
    check = cli("config", "--check", str(config)) if config is not None else Run(0, "", "")
    sim = cli("simulate", *with_cfg, "--out", str(log), *SIM)
    replay_with = with_cfg if replay_config is None else ["--config", str(replay_config)]
    rep = cli("replay", str(log), *replay_with, *extra)
    return check, sim, rep


def assert_reads_like_contract(windows: list[dict[str, object]], contract: dict[float, float],
                               why: object = "") -> None:
    """Every window ok, without a fault; each of the contract's windows there, reading its ζ2
    within ``ZETA2_TOLERANCE``. A layout whose clocks settle sooner (samples numbered from
    their stamps) may start one hop earlier: that window must be ok too."""
    assert windows and all(w["status"] == "ok" and not w["faults"] for w in windows), why
    got = {float(w["window_end"]): float(w["zeta2"]) for w in windows}  # type: ignore[arg-type]
    first = min(contract)
    assert set(contract) <= set(got) and all(first - 10.0 - 1e-6 <= end for end in got), (sorted(got), why)
    assert max(abs(got[end] - z) for end, z in contract.items()) < ZETA2_TOLERANCE, why
