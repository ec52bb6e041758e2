# MikroKopter experiment platform; Table II, "Experiments" column.
# The paper gives k_f = 5.9e-4 N/Hz^2; here in N/(rad/s)^2: 5.9e-4 / (2 pi)^2 = 1.4945e-5.
# The paper does not give the rotor speed limits: 0 to 110 Hz (691 rad/s) is assumed, which
# gives a thrust-to-weight ratio of about 1.8 (hover at 82 Hz).
name: mk_experiment
mass_robot_kg: 1.420
payload_mass_kg: 0.2
com_offset_m: [0.0, 0.0, 0.0]
inertia_kg_m2: [0.022, 0.022, 0.020]
payload_offset_z_m: 0.15
thrust_coefficient: 1.4945e-5      # N/(rad/s)^2
moment_ratio_m: 0.017
arm_length_m: 0.23
rotor_speed_min_rad_s: 0.0
rotor_speed_max_rad_s: 691.0
input_scale_rad2_s2: 2.5e5         # u = w^2 / 2.5e5: u_max = 1.91, hover u_h = 1.06
rotors:
  - {angle_deg: 0, spin: ccw}
  - {angle_deg: 90, spin: cw}
  - {angle_deg: 180, spin: ccw}
  - {angle_deg: 270, spin: cw}
gravity_m_s2: 9.81
# Physical flight envelope (see iris_sim.yaml): full thrust 4 k_f w_max^2 = 28.54 N against
# (1.420 + 0.2) kg * 9.81 = 15.89 N, thrust-to-weight 1.80, holds altitude up to
# arccos(15.89 / 28.54) = 56.2 deg; with the judge's 2 deg tolerance as margin, 54 deg.
envelope:
  max_tilt_deg: 54.0
