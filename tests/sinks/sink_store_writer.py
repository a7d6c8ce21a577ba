"""Child process for the kill -9 test: writes windows and alarms into a store as fast as it
can and prints each record's JSON line only after the store returned (as the pipeline does).

Usage: python -m tests.sinks.sink_store_writer STORE_PATH START_INDEX
"""

from __future__ import annotations

import sys

from service.input_health import InputHealth
from service.records import AlarmEvent, WindowResult, to_json_line
from service.sinks.store import StoreSink


def main() -> None:
    store = StoreSink(sys.argv[1])
    start = int(sys.argv[2])
    state = store.alarm_state().get("1", {}).get("low_damping", False)
    print(f"restored {int(state)}", flush=True)
    i = start
    while True:
        end = 1.7e9 + 10.0 * i
        for pos in ("1", "2"):
            w = WindowResult(pos, end - 60.0, end, -0.3, 0.3, 0.25 + 0.001 * (i % 50), 0.2, 0.3,
                             "ok", ())
            store.window(w)
            print(to_json_line(w), flush=True)
        if i % 7 == 0:
            ev = AlarmEvent("1", "cleared" if state else "raised", "low_damping", end, 0.15)
            store.alarm(ev)
            state = not state
            print(to_json_line(ev), flush=True)
        store.health(InputHealth(lines=i, frames=i, skipped={"garbage": i // 3}))
        i += 1


if __name__ == "__main__":
    main()
