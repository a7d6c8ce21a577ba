"""dampwatch: condition monitoring of railway secondary vertical dampers.

Subpackages: ``physics`` and ``dsp`` (pure numerics, nothing of the project), ``canio``
(frames, DBC decoding, clock recovery), ``monitor`` (ring buffer, windows, estimate,
alarms, pipeline), ``sinks`` (outputs: the ``Sink`` protocol the monitor writes to, the
store, JSON lines, MQTT, metrics), ``sim`` (simulated recordings), ``diagnose`` (model
discrepancy), ``report`` (plots and HTML from a store), ``reproduce`` (the paper's figures
and numbers), ``commands`` (one module per CLI subcommand, wired by ``cli``).
"""

__version__ = "0.1.0"
