# dampwatch default configuration. Every key is validated (service/config.py); unknown keys
# are errors. Any value can be overridden from the environment, e.g.
#   DAMPWATCH_BUS__CHANNEL=can1  DAMPWATCH_ALARMS__ZETA2_LOW=0.18
# Relative paths are resolved against this file's own folder.

vehicle:            # nominal 2DOF parameters per wheelset share (paper eq. 14/15)
  m1_kg: 485.0      # bogie
  m2_kg: 9000.0     # car body
  omega1_rad_s: 38.0  # primary (bogie) natural frequency, 6 Hz
  omega2_rad_s: 8.2   # secondary (body) natural frequency, 1.3 Hz
  zeta1: 0.1
  zeta2: 0.3

bus:                # live input: any python-can interface
  interface: socketcan
  channel: can0
  bitrate: null
  options: {}
  reconnect_initial_s: 0.5
  reconnect_max_s: 30.0

can:
  dbc: ../dbc/dampwatch.dbc
  speed_message: VEHICLE_SPEED
  sample_rate_hz: 200.0
  positions:
    - {name: "1", axle: AXLE_ACCEL,   bogie: BOGIE_ACCEL,   body: BODY_ACCEL}
    - {name: "2", axle: AXLE_ACCEL_2, bogie: BOGIE_ACCEL_2, body: BODY_ACCEL_2}
    - {name: "3", axle: AXLE_ACCEL_3, bogie: BOGIE_ACCEL_3, body: BODY_ACCEL_3}
    - {name: "4", axle: AXLE_ACCEL_4, bogie: BOGIE_ACCEL_4, body: BODY_ACCEL_4}

clock:
  max_ppm: 200.0
  max_jitter_s: 0.005
  fit_span_s: 60.0
  settle_stderr_s: 6.0e-05

window:
  length_s: 60.0
  hop_s: 10.0
  buffer_s: 60.0
  interpolation: cubic  # linear | cubic: channels put on one grid (cubic adds < 1 us skew at 12 Hz)
  max_gap_samples: 2    # a sample step up to this is bridged; larger gaps are masked (a node packing
                        # k samples per frame also bridges one lost frame when it is short: README)

band:
  low_hz: 5.0
  high_hz: 12.0
  order: 4

quality:
  max_missing_fraction: 0.05
  max_saturated_fraction: 0.001
  min_channel_std: 0.001
  min_bogie_band_rms: 0.05
  min_coherence: 0.5
  speed_min_kmh: 20.0
  speed_max_kmh: 250.0
  require_speed: false
  max_band_gain: 1.5    # |H body/bogie| in band above this: bogie/body wiring swapped
  min_phase_lead: 0.05  # body leading the bogie by more than this (mean sin): implausible

estimate:
  mapping: eq18     # eq18 (the paper's constants), model (curve from the vehicle above) or
                    # weighted (the vehicle's 2DOF curve under each window's measured excitation)
  interval: random+mapping  # random (rho's random error and the clocks' timing error) or
                            # random+mapping (also spans the other reading: weighted for
                            # eq18 and model, eq18 for weighted)
  eq18: {a: 0.03167, b: 0.46062, r: 0.31583}
  confidence: 0.90
  coherence_correction: true  # read zeta2 from rho / sqrt(share of the body's band power
                              # coherent with the bogie): sensor noise reads as extra damping
alarms:
  zeta2_low: 0.20
  zeta2_high: 0.45
  hysteresis: 0.02
  raise_windows: 3
  clear_windows: 3
  sensor_fault_windows: 2

store:
  path: null          # SQLite file (WAL); run/replay --store PATH overrides it
  synchronous: normal # normal: survives crash/kill -9; full: also power loss (fsync per window)
  busy_timeout_s: 5.0
  retention_days: null  # drop windows this much older than the newest one (pruned every
                        # 1000 windows; alarms and stats are kept); null keeps all

mqtt:
  enabled: false
  host: 127.0.0.1
  port: 1883
  vehicle_id: vehicle-1
  topic_prefix: dampwatch
  qos: 1
  tls: false

metrics:
  enabled: false
  host: 127.0.0.1
  port: 9108

diagnose:           # dampwatch diagnose (offline); see service/config.py for each knob
  nperseg: 1024
  f_min_hz: 0.4
  f_max_hz: 30.0
  settle_s: 10.0
  model_floor: 0.01
  amplitude_classes: 2
  amplitude_window_s: 15.0
  block_s: 30.0
  margin_rel: 0.02
  margin_abs: 12.0
  band_width_hz: 1.0
  band_alpha: 0.001
  amplitude_alpha: 0.0001
  asymmetry_t: 6.0
  asymmetry_min: 0.05
  unexplained_reduced_chi2: 1.6
  nominal_uncertainty: 0.10
  wheelbase_m: 2.56
  max_delay_s: 0.05
  max_nfev_coarse: 30
  max_nfev: 10
  max_held_out: 3
  max_nfev_held_out: 4
