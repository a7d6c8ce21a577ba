"""Fleet scale: many vehicles' results in one Parquet dataset, analysed on Dask.

- ``schema``: the three tables (windows, alarms, health) as Arrow schemas, their keys, and
  the conversion of JSON-lines records into rows.
- ``dataset``: the one writer of a dataset folder: hive partitions by vehicle and date,
  crash-atomic commits, one row per key.
- ``archive``: which logs belong to which vehicle (folder tree or manifest).
- ``analyse``: one task per log on a Dask cluster, results committed as they arrive.
- ``mqtt_ingest``: the vehicles' MQTT uplink appended to the same dataset.
- ``trend`` (pure numbers), ``report`` (DuckDB queries, ``maintenance.json``),
  ``report_plots`` and ``report_html`` (the PNGs and the one self-contained page): the
  maintenance view.
"""
