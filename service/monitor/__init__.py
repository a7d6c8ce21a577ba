"""The monitor: CAN frames to damping verdicts, live and replayed.

    ring.py      ChannelRing: fixed-memory samples of one channel after clock recovery
    window.py    one window of a position on one time grid, with its validity mask
    quality.py   gates: sensor faults and conditions, as reasons
    gate.py      stage 1 of a window: align + channel and speed gates -> WindowInputs
    estimate.py  stage 2: signed ρ (eq. 17), ζ2 via the chosen mapping, interval -> Estimate
    coherence.py the coherent share of the body's band power (stage 2's noise correction)
    calibrated.py  a calibration's band, mapping and model per position (estimate.calibration)
    noise_floor.py the sensor noise floor measured in a window (the calibrated excitation gate)
    evaluate.py  stage 3 (decide -> WindowResult) and WindowEvaluator, which calls the three
    joint.py     the car-level step: a front/rear pair of one window end read together
    alarms.py    AlarmMachine: low/high damping and sensor-fault alarms per position
    pipeline.py  Pipeline: frames -> decode -> clocks -> rings -> windows -> sink
    replay.py    replay(paths, config, sink, realtime=...) -> ReplaySummary
    live.py      run_live(config, sink, stop, ...) -> LiveSummary

The records it produces (``WindowResult``, ``AlarmEvent``) live in ``service.records``, which
the sinks share without importing the monitor.
"""
