# flightctl serve: experiment settings (100 Hz, ST-MPC N = 20, MikroKopter), on the NUC.
# Every key is checked on load (unit, range); see flightctl/service/config.py.
scenario: track-A-experiment   # mk_experiment + tracking_experiment
controller: st-mpc           # mpc | st-mpc | st-mpc-lqr | zoro
horizon: 20                  # N (Table III, experiments)
rate_hz: 100                 # control loop, independent of the OCP dt (25 ms)
log_path: ""                 # per-cycle JSON lines (+ summaries); "" for none
log_max_bytes: 50000000     # rotate the cycle log at 50 MB (about 25 min at 50 Hz)
log_backups: 3              # keep log_path.1 .. log_path.3
link:
  device: udpin:127.0.0.1:14540   # we listen; the vehicle (flightctl sitl) sends here
  system_id: 1               # ours: the vehicle's system, as an onboard computer
  component_id: 191          # MAV_COMP_ID_ONBOARD_COMPUTER; arm commands go here
  vehicle_system_id: 1       # ODOMETRY / HEARTBEAT accepted only from this system
  vehicle_component_id: 1    # addressee of SET_ACTUATOR_CONTROL_TARGET
  command_sources: [[1, 1], [255, 190]]   # [system, component] allowed to command us:
                             # the vehicle's autopilot and a ground station (0 = any component)
  heartbeat_period_s: 1.0
  peer_timeout_s: 3.0
  actuator_message: hil_actuator_controls   # or set_actuator_control_target
  rotor_order: [0, 1, 2, 3]  # output channel of rotor i
  quaternion_tolerance: 0.01
  max_datagram_bytes: 4096
  tlog_path: ""              # .tlog of every packet sent and accepted; "" for none
estimate:                    # plausibility of an estimate; outside: rejected (implausible)
  flight_volume_min_enu_m: [-50, -50, -1]   # m, world ENU
  flight_volume_max_enu_m: [50, 50, 50]
  flight_volume_margin_m: 10   # accepted beyond the volume
  # null: the vehicle's physical limit (thrust-to-weight, rotor torques, inertia, envelope;
  # flightctl/service/plausibility.py); a value may only narrow it
  speed_max_m_s: null          # m/s, |v|
  angular_rate_max_rad_s: null # rad/s per body axis, at most gyro_full_scale_rad_s
  acceleration_max_m_s2: null  # m/s^2, |dv/dt| between two estimates
  angular_acceleration_max_rad_s2: null   # rad/s^2 per axis, plus the gyroscopic part
  overshoot_s: 1.0             # s at the acceleration limit beyond the envelope's speed
  gyro_full_scale_rad_s: 34.9  # 2000 deg/s
  position_noise_m: 0.5        # two estimates may differ by this beyond limit x time
  velocity_noise_m_s: 0.5
  attitude_noise_rad: 0.2
  angular_rate_noise_rad_s: 2.0
  time_jump_tolerance_s: 0.5   # estimator time ahead of the local time elapsed
failsafe:
  stale_after_s: 0.06        # estimate older than this -> LEVEL (closed loop, see README)
  freeze_repeats: 2          # identical accepted ODOMETRY in a row -> frozen -> LEVEL
  attitude_fresh_s: 0.05     # ATTITUDE_QUATERNION fresher than this flies LEVEL/DESCEND
  height_fresh_s: 0.3        # VFR_HUD (height, climb rate) fresher than this is used
  velocity_young_s: 1.0      # dead-reckoned horizontal velocity believed this long
  level_s: 0.5               # LEVEL holds the height this long, then DESCEND
  descent_m_s: 0.5           # DESCEND's sink rate
  descent_timeout_s: 20.0    # then hand over to the autopilot (MAV_CMD_NAV_LAND)
  recovery_valid_estimates: 5    # fresh valid estimates in a row to re-initialise, NOMINAL
realtime:
  sched_fifo_priority: 80    # needs LimitRTPRIO (systemd unit) or CAP_SYS_NICE
  cpu_affinity: [1]          # keep the loop off CPU 0 (interrupts)
  mlockall: true             # needs LimitMEMLOCK=infinity
  gc_freeze: true
  overrun_fraction: 1.2
  watchdog_ping_s: 0.5
  cycle_budget_ms: 0         # most a cycle may take; a QP that would run past it fails
                             # (FALLBACK, counted); 0: 0.9 of the period
  affine_feedback: true      # the feedback evaluates the prepared QP's affine solution
                             # (checked; ProxQP where it does not hold)
signing:
  enabled: false
  key_path: ""
  timestamp_path: ""
  link_id: 0
  future_tolerance_s: 1.0    # received stamps further ahead of our clock: rejected
  new_stream_window_s: 1.0   # a stream's first packet after start: at most this old
