"""The monitor: CAN frames to damping verdicts, live and replayed.

    ring.py      ChannelRing: fixed-memory samples of one channel after clock recovery
    window.py    one window of a position on one time grid, with its validity mask
    quality.py   gates: sensor faults and conditions, as reasons
    estimate.py  signed ρ (eq. 17), ζ2 via the signed mapping, interval, weighted cross-check
    evaluate.py  WindowEvaluator: one window's data -> WindowResult
    alarms.py    AlarmMachine: low/high damping and sensor-fault alarms per position
    pipeline.py  Pipeline: frames -> decode -> clocks -> rings -> windows -> sink
    replay.py    replay(paths, config, sink, realtime=...) -> ReplaySummary
    live.py      run_live(config, sink, stop, ...) -> LiveSummary

The records it produces (``WindowResult``, ``AlarmEvent``) live in ``service.records``, which
the sinks share without importing the monitor.
"""
