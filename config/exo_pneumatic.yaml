# exo_pneumatic: ROS 2 parameters of the simulated plant, the twelve drives and the mode manager.
# Load with --ros-args --params-file <this file>; bringup and session load it by default.
# Units are SI (rad, m, kg, Pa absolute, N m); every value shown is the built-in default.
/**:
  ros__parameters:
    # Drive unit geometry (paper section 2), shared by the plant and the drives.
    geometry:
      s1_m2: 0.000804  # piston area s1, m^2
      s2_m2: 0.000725  # piston area s2, m^2
      reel_radius_m: 0.032  # reel radius r, m
      length_m: 0.125  # cylinder length L, m
      x0_m: 0.0625  # piston position X0 at the stroke centre, m
      p_atm_pa: 100000.0  # atmospheric pressure, Pa absolute
      polytropic_n: 1.0  # polytropic exponent n (1 isothermal, 1.4 adiabatic)
      dead_volume_a_m3: 0.0  # dead volume of line a, m^3
      dead_volume_b_m3: 0.0  # dead volume of line b, m^3
    # Drive tuning (joint_drive), shared by the twelve drives.
    vacuum_floor_pa: 5000.0  # lowest line pressure ever commanded, Pa abs
    supply_ceiling_pa: 600000.0  # highest line pressure ever commanded, Pa abs
    tolerance_pa: 1500.0  # a closed line further than this is re-trimmed, Pa
    patient_stiffness_nm_per_rad: 0.0  # stiffness asked for in patient_in_charge (0 = least)
    robot_stiffness_nm_per_rad: 15.0  # stiffness asked for in robot_in_charge, N m/rad
    robot_damping_nms_per_rad: 0.0  # damping added in robot_in_charge, N m s/rad
    follow_threshold_rad: 0.1  # patient_in_charge re-traps beyond this deviation, rad
    max_torque_step_nm: 0.5  # bound on the reference torque change per cycle, N m
    ramp_rate_pa_s: 100000.0  # rate of a line reference change, Pa/s
    robot_max_velocity_rad_s: 0.6  # speed of the robot_in_charge set position, rad/s
    robot_max_lead_rad: 0.25  # the robot set position moves on only while it leads the joint by less than this (a held-back joint is not wound up), rad (0 = no bound)
    robot_max_acceleration_rad_s2: 2.0  # the robot set position decelerates into its goal at this rate, rad/s^2 (0 = no ramp)
    slow_zone_rad: 0.15  # robot_in_charge slows within this distance of the range ends, rad
    # patient_in_charge torque servo: Q_p = Q_comp(q) - g_b b q' - g_c F_c tanh(q'/v_c) - g_J J q''
    patient_viscous_gain: 0.5  # fraction of the joint's viscous friction cancelled
    patient_coulomb_gain: 0.5  # fraction of the joint's Coulomb friction cancelled
    patient_inertia_gain: 0.5  # fraction of the joint's inertia cancelled (filtered acceleration)
    coulomb_velocity_rad_s: 0.05  # v_c of the Coulomb compensation, rad/s
    acceleration_filter_s: 0.02  # time constant of the acceleration low-pass filter, s
    patient_tolerance_pa: 1500.0  # tolerance of the patient_in_charge torque servo, Pa
    patient_hold_stiffness_nm_per_rad: 3.0  # spring towards an anchor dragged along beyond the band, N m/rad
    patient_hold_band_rad: 0.02  # the anchor follows the joint this far behind, rad
    patient_servo_engage_velocity_rad_s: 0.08  # the servo engages when the joint moves faster than this, rad/s
    patient_servo_release_velocity_rad_s: 0.04  # ... stays engaged while it moves faster than this, rad/s
    patient_servo_creep_rad: 0.02  # ... or when it has crept this far from where its chambers were trapped, rad
    patient_servo_still_rad: 0.005  # ... or while it creeps more than this within a linger, rad
    patient_servo_linger_s: 0.3  # ... lets go this long after: at rest the trapped air holds the joint, valves closed, s
    patient_servo_max_latency_s: 0.03  # the servo acts only on a command path known to act within this; slower: trapped air alone, s
    patient_servo_switch_latency_s: 0.01  # after a switch from another mode, on a path slower than this, the servo waits for the lines' ramp down, s
    velocity_filter_s: 0.02  # the measured velocity is low-pass filtered with this time constant before use, s (0: as measured)
    # assist_as_needed (docs/drive.md#assist-as-needed): dK/dt = gain (|e| - deadband) - (K - K_min) / forgetting_time
    assist:
      gain_nm_per_rad2_s: 60.0  # stiffness rise per rad of tracking error beyond the deadband, N m/rad per (rad s)
      forgetting_time_s: 2.5  # time constant of the decay to the patient_in_charge stiffness, s
      deadband_rad: 0.03  # tracking errors up to this do not raise the stiffness, rad
      max_rate_nm_per_rad_s: 10.0  # bound on the stiffness change, N m/rad per s
      max_stiffness_nm_per_rad: 15.0  # ceiling of the adapted stiffness (its stiffness target), N m/rad
    control_rate_hz: 200.0  # drive control rate, Hz
    stale_timeout_s: 0.025  # inputs older than this -> safe state (valves closed), s
    valve_keepalive_s: 0.04  # valves sent on change and at least this often, s (0 = every cycle)
    # Per-joint data, read by the plant and by the drive of that joint.
    # Ranges of motion (paper): J1 15 deg, J2 15 deg, J3 120 deg, J4 120 deg, J5 150 deg, J6 135 deg.
    left_j1:
      lower_rad: -0.1309
      upper_rad: 0.1309
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.1
      horizontal_rad: 0.0
      inertia_kgm2: 0.02
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    left_j2:
      lower_rad: -0.1309
      upper_rad: 0.1309
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.1
      horizontal_rad: 0.0
      inertia_kgm2: 0.02
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    left_j3:
      lower_rad: -1.047198
      upper_rad: 1.047198
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.631546
      com_m: 0.25
      horizontal_rad: 0.0
      inertia_kgm2: 0.12
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    left_j4:
      lower_rad: -1.047198
      upper_rad: 1.047198
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 0.61183
      com_m: 0.25
      horizontal_rad: 0.0
      inertia_kgm2: 0.12
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    left_j5:
      lower_rad: -1.308997
      upper_rad: 1.308997
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.359622
      com_m: 0.15
      horizontal_rad: 0.0
      inertia_kgm2: 0.04
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    left_j6:
      lower_rad: -1.178097
      upper_rad: 1.178097
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.05
      horizontal_rad: 0.0
      inertia_kgm2: 0.04
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j1:
      lower_rad: -0.1309
      upper_rad: 0.1309
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.1
      horizontal_rad: 0.0
      inertia_kgm2: 0.02
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j2:
      lower_rad: -0.1309
      upper_rad: 0.1309
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.1
      horizontal_rad: 0.0
      inertia_kgm2: 0.02
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j3:
      lower_rad: -1.047198
      upper_rad: 1.047198
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.631546
      com_m: 0.25
      horizontal_rad: 0.0
      inertia_kgm2: 0.12
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j4:
      lower_rad: -1.047198
      upper_rad: 1.047198
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 0.61183
      com_m: 0.25
      horizontal_rad: 0.0
      inertia_kgm2: 0.12
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j5:
      lower_rad: -1.308997
      upper_rad: 1.308997
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.359622
      com_m: 0.15
      horizontal_rad: 0.0
      inertia_kgm2: 0.04
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
    right_j6:
      lower_rad: -1.178097
      upper_rad: 1.178097
      stroke_centre_rad: 0.0
      set_position_rad: 0.0
      mass_kg: 1.019716
      com_m: 0.05
      horizontal_rad: 0.0
      inertia_kgm2: 0.04
      viscous_nms_per_rad: 0.3
      coulomb_nm: 0.05
sim_plant:
  ros__parameters:
    joint_names: [left_j1, left_j2, left_j3, left_j4, left_j5, left_j6, right_j1, right_j2, right_j3, right_j4, right_j5, right_j6]
    rate_hz: 200.0  # publication rate, Hz
    step_s: 0.001  # internal integration step, s
    realtime: true  # false: lockstep with the drives, as fast as they answer
    supply_pa: 600000.0  # supply pressure, Pa abs
    vacuum_pa: 0.0  # vacuum source, Pa abs (the paper's full vacuum)
    # The hardware it imitates (hardware.*: valve timing, transducers, encoders, command
    # transport) defaults to the lab profile; config/hardware/*.yaml, loaded after this file,
    # choose another (ideal.yaml: the ideal plant).
    seed: 0  # noise and jitter seed
    valve_timeout_s: 0.1  # a joint whose valve command is older is closed, sim s
    open_valve_timeout_s: 0.02  # ... and one in a pulse, sooner, sim s
    startup_brake_s: 3.0  # joints held at start while the drives build pressure, sim s
    human_stiffness_nm_per_rad: 30.0  # simulated patient impedance
    human_damping_nms_per_rad: 2.0
left_j1_drive:
  ros__parameters:
    joint: left_j1
left_j2_drive:
  ros__parameters:
    joint: left_j2
left_j3_drive:
  ros__parameters:
    joint: left_j3
left_j4_drive:
  ros__parameters:
    joint: left_j4
left_j5_drive:
  ros__parameters:
    joint: left_j5
left_j6_drive:
  ros__parameters:
    joint: left_j6
right_j1_drive:
  ros__parameters:
    joint: right_j1
right_j2_drive:
  ros__parameters:
    joint: right_j2
right_j3_drive:
  ros__parameters:
    joint: right_j3
right_j4_drive:
  ros__parameters:
    joint: right_j4
right_j5_drive:
  ros__parameters:
    joint: right_j5
right_j6_drive:
  ros__parameters:
    joint: right_j6
mode_manager:
  ros__parameters:
    initial_mode: patient_in_charge
