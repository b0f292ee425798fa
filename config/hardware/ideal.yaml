# The ideal hardware profile of sim_plant: valves act in the step they are switched in,
# exact pressure and position readings, the exact velocity, commands act in the step they
# are given in (the plant of the paper figures). Load after config/exo_pneumatic.yaml:
#   --ros-args --params-file config/exo_pneumatic.yaml --params-file config/hardware/ideal.yaml
/**:
  ros__parameters:
    hardware:
      valve_open_dead_time_s: 0.0
      valve_open_switch_time_s: 0.0
      valve_close_dead_time_s: 0.0
      valve_close_switch_time_s: 0.0
      pressure_noise_std_pa: 0.0
      pressure_lag_s: 0.0
      pressure_resolution_pa: 0.0
      encoder_resolution_rad: 0.0
      encoder_noise_std_rad: 0.0
      velocity_filter_s: 0.0
      command_delay_s: 0.0
      command_jitter_s: 0.0
