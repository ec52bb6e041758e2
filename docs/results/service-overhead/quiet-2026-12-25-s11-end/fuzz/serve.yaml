controller: st-mpc
estimate:
  acceleration_max_m_s2: null
  angular_acceleration_max_rad_s2: null
  angular_rate_max_rad_s: null
  angular_rate_noise_rad_s: 2.0
  attitude_noise_rad: 0.2
  command_timing_std_s: 0.002
  flight_volume_margin_m: 10
  flight_volume_max_enu_m:
  - 50
  - 50
  - 50
  flight_volume_min_enu_m:
  - -50
  - -50
  - -1
  gyro_full_scale_rad_s: 34.9
  latency_s: 0.0
  noise_std:
  - 0
  - 0
  - 0
  - 0
  outlier_probability: 1.0e-06
  overshoot_s: 1.0
  position_noise_m: 0.5
  speed_max_m_s: null
  time_jump_tolerance_s: 0.5
  velocity_noise_m_s: 0.5
estimation: false
failsafe:
  attitude_fresh_s: 0.05
  descent_m_s: 0.5
  descent_timeout_s: 20.0
  freeze_repeats: 2
  height_fresh_s: 0.3
  level_s: 0.5
  obstacle_margin_m: 0.1
  recovery_valid_estimates: 5
  stale_after_s: 0.05
  velocity_young_s: 1.0
horizon: null
link:
  actuator_message: hil_actuator_controls
  command_sources:
  - - 1
    - 1
  - - 255
    - 190
  component_id: 191
  device: udpin:127.0.0.1:14540
  gcs_device: ''
  heartbeat_period_s: 1.0
  max_datagram_bytes: 4096
  peer_timeout_s: 3.0
  quaternion_tolerance: 0.01
  rotor_order:
  - 0
  - 1
  - 2
  - 3
  system_id: 1
  tlog_path: ''
  vehicle_component_id: 1
  vehicle_system_id: 1
log_backups: 3
log_max_bytes: 50000000
log_path: ''
phases:
  acceleration_m_s2: 1.0
  auto_hold_s: 1.0
  auto_sortie: false
  climb_m_s: 0.5
  descent_m_s: 0.3
  idle_input_fraction: 0.1
  land_sink_m: 0.5
  mission_start_tolerance_m: 0.3
  on_ground_height_m: 0.1
  setpoint_timeout_s: 0.5
  takeoff_height_m: null
  takeoff_tolerance_m: 0.05
  touchdown_height_m: 0.1
  touchdown_s: 0.3
  touchdown_speed_m_s: 0.2
  touchdown_thrust_fraction: 0.7
  trajectory_speed_m_s: 0.5
rate_hz: 50
realtime:
  affine_feedback: true
  cpu_affinity: []
  cycle_budget_ms: 0.0
  gc_freeze: true
  mlockall: false
  overrun_fraction: 1.2
  sched_fifo_priority: 0
  watchdog_ping_s: 0.5
scenario: track-A
signing:
  enabled: false
  future_tolerance_s: 1.0
  key_path: ''
  link_id: 0
  new_stream_window_s: 1.0
  timestamp_path: ''
