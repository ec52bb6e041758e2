# flightctl serve: simulation settings (50 Hz, ST-MPC N = 25 on track-A, SITL on loopback).
# Every key is checked on load (unit, range); see flightctl/service/config.py.
scenario: track-A            # reference, vehicle (Table II) and OCP (Table III) to fly
controller: st-mpc           # mpc | st-mpc | st-mpc-lqr | zoro
horizon: null                # N; null: the scenario controller's (Table III/IV: 25), as `sim` flies it
rate_hz: 50                  # control loop, independent of the OCP dt
estimation: false            # estimate p in flight (serve --estimate; controller `estimation`)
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
  gcs_device: ""             # a ground station's endpoint, e.g. udpin:0.0.0.0:14550 (commands,
                             # setpoints; never the actuator stream); "" for none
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
  noise_std: [0, 0, 0, 0]      # the odometry's noise (r m, v m/s, q, w rad/s): for estimation
  latency_s: 0.0               # the odometry's latency, measured to received
  command_timing_std_s: 0.002  # how well estimation knows when a command took effect
  outlier_probability: 1.0e-6  # estimation ignores samples this improbable (chi^2, 13 dof)
failsafe:
  stale_after_s: 0.05        # estimate older than this -> LEVEL (closed loop, see README);
                             # at 50 Hz: after 3 missed estimates, clear of the rounding of
                             # a 0.06 s limit (which took 3 or 4 periods, 60 or 80 ms)
  freeze_repeats: 2          # identical accepted ODOMETRY in a row -> frozen -> LEVEL
  attitude_fresh_s: 0.05     # ATTITUDE_QUATERNION fresher than this flies LEVEL/DESCEND
  height_fresh_s: 0.3        # VFR_HUD (height, climb rate) fresher than this is used
  velocity_young_s: 1.0      # dead-reckoned horizontal velocity believed this long
  level_s: 0.5               # LEVEL holds the height this long, then DESCEND
  obstacle_margin_m: 0.1     # LEVEL/DESCEND keep this far from the aperture wall, boxes
  descent_m_s: 0.5           # DESCEND's sink rate
  descent_timeout_s: 20.0    # then hand over to the autopilot (MAV_CMD_NAV_LAND)
  recovery_valid_estimates: 5    # fresh valid estimates in a row to re-initialise, NOMINAL
realtime:
  sched_fifo_priority: 0     # 0: leave the policy (shared laptop); the NUC uses 80
  cpu_affinity: []           # e.g. [1]
  mlockall: false
  gc_freeze: true
  overrun_fraction: 1.2
  watchdog_ping_s: 0.5
  cycle_budget_ms: 0         # most a cycle may take; a QP that would run past it fails
                             # (FALLBACK, counted); 0: 0.9 of the period
  affine_feedback: true      # the feedback evaluates the prepared QP's affine solution
                             # (checked; ProxQP where it does not hold): receive-to-send
                             # p99 0.7 ms against 1.9 (docs/results/service-overhead/feedback-s11)
signing:
  enabled: false
  key_path: ""
  timestamp_path: ""
  link_id: 0
  future_tolerance_s: 1.0    # received stamps further ahead of our clock: rejected
  new_stream_window_s: 1.0   # a stream's first packet after start: at most this old
phases:                      # flight phases (README: A whole sortie)
  on_ground_height_m: 0.1    # armed this close above the floor: IDLE, else MISSION at once
  idle_input_fraction: 0.1   # rotor input on the ground while armed, of hover
  takeoff_height_m: null     # NAV_TAKEOFF without a height; null: the scenario's start
  climb_m_s: 0.5             # takeoff reference climb rate
  descent_m_s: 0.3           # landing reference sink rate
  acceleration_m_s2: 1.0     # of the takeoff and landing references
  takeoff_tolerance_m: 0.05  # TAKEOFF -> HOLD this close to the height
  land_sink_m: 0.5           # the landing reference ends this far below the floor
  touchdown_height_m: 0.1    # touchdown: estimate this close above the floor,
  touchdown_speed_m_s: 0.2   #   |vz| below this,
  touchdown_thrust_fraction: 0.7   # collective below this of hover,
  touchdown_s: 0.3           #   all for this long: disarm
  setpoint_timeout_s: 0.5    # OFFBOARD without a setpoint this long: HOLD
  trajectory_speed_m_s: 0.5  # a trajectory point sent without a speed
  max_setpoint_jump_m: 1.0   # position setpoints farther from the reference are refused
  max_yaw_rate_rad_s: 2.0    # setpoints with a faster yaw rate are refused
  mission_start_tolerance_m: 0.3   # MISSION_START only this close to the scenario's start
  auto_sortie: false         # serve --sortie: take off, mission, land without commands
  auto_hold_s: 1.0           # auto_sortie: idle and hold this long between steps
