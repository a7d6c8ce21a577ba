"""64-byte CAN FD layouts whose frames each carry many samples, so that a frame's samples
span tens of sample periods (75 ms for 16 samples at 200 Hz, 155 ms for 32).

One position (axle, bogie, body), written with the DBC builders of the layout tests.
"""

from __future__ import annotations

from tests.canio.layout_dbcs import ROLES, SPEED, Layout, _messages, _positions, _uint, _value

FD_BYTES = 64


def fd_wide(k: int) -> Layout:
    """k int16 samples a 64-byte FD message, oldest first, then an 8-bit frame counter while
    there is room for one; a full frame (k = 32) has no counter (samples numbered from stamps)."""
    if not 1 <= k <= 8 * FD_BYTES // 16:
        raise ValueError(f"{k} int16 samples do not fit {FD_BYTES} bytes")
    counted = 16 * k + 8 <= 8 * FD_BYTES
    body = "".join(f"BO_ {272 + i} {r.upper()}_ACCEL: {FD_BYTES} NODE\n"
                   + "".join(_value(f"AccelZ_{j}", 16 * j, r) for j in range(k))
                   + (_uint("Counter", 16 * k, 8) if counted else "") + "\n" for i, r in enumerate(ROLES))
    values = ", ".join(f"AccelZ_{j}" for j in range(k))
    counter = "counter: Counter, counts: frames" if counted else "counter: null"
    return Layout(f"fd_64_bytes_{k}_samples", _messages(body + SPEED), _positions(
        f"{{{{message: {{name}}, value: [{values}], {counter}, status: null}}}}"))


WIDE_FD_LAYOUTS: tuple[Layout, ...] = (fd_wide(16), fd_wide(32))
