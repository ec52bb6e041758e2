# 3DR Iris as in the PX4 SITL gazebo package; Table II, "Simulations" column.
# Body frame FLU (x forward, y left, z up); '+' layout, rotor 0 on the +x arm.
name: iris_sim
mass_robot_kg: 1.535
payload_mass_kg: 0.2
com_offset_m: [0.0, 0.0, 0.0]
inertia_kg_m2: [0.029, 0.029, 0.055]
payload_offset_z_m: 0.15
thrust_coefficient: 5.86e-6        # N/(rad/s)^2
moment_ratio_m: 0.06               # drag torque = k_m * thrust
arm_length_m: 0.28
rotor_speed_min_rad_s: 0.0
rotor_speed_max_rad_s: 1100.0      # Iris max rotor speed in the gazebo model
input_scale_rad2_s2: 1.0e6         # u = w^2 / 1e6: u_max = 1.21, hover u_h = 0.726
rotors:
  - {angle_deg: 0, spin: ccw}
  - {angle_deg: 90, spin: cw}
  - {angle_deg: 180, spin: ccw}
  - {angle_deg: 270, spin: cw}
gravity_m_s2: 9.81
# Physical flight envelope (scenarios may only narrow it; one that says nothing about tilt
# flies the 45 degree default, flightctl/scenario.py). Tilt: full thrust 4 k_f w_max^2 =
# 28.36 N against the weight (1.535 + 0.2) kg * 9.81 = 17.02 N, thrust-to-weight 1.67, holds
# altitude up to arccos(17.02 / 28.36) = 53.1 deg. The limit keeps the plant judge's 2 deg
# tolerance (flightctl/envelope.py) as margin: at 51 + 2 = 53 deg full thrust still holds
# altitude (at 51 deg with 5 % to spare). The speeds are the defaults (5 m/s, 3 m/s).
envelope:
  max_tilt_deg: 51.0
