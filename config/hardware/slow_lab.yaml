# The slow lab hardware profile of sim_plant: the lab profile (lab.yaml, its sources in
# docs/plant.md) with valve commands 30 ms late (+-5 ms of jitter: a slow or loaded command
# path) and twice the lab's sensor noise. Load after config/exo_pneumatic.yaml:
#   --ros-args --params-file config/exo_pneumatic.yaml --params-file config/hardware/slow_lab.yaml
/**:
  ros__parameters:
    hardware:
      valve_open_dead_time_s: 0.003  # as lab.yaml
      valve_open_switch_time_s: 0.001
      valve_close_dead_time_s: 0.003
      valve_close_switch_time_s: 0.001
      pressure_noise_std_pa: 200.0  # twice the lab's
      pressure_lag_s: 0.001
      pressure_resolution_pa: 76.28928898382667
      encoder_resolution_rad: 0.0003834951969714103
      encoder_noise_std_rad: 0.0020943951023931952  # twice the lab's (0.12 deg)
      velocity_filter_s: 0.02
      command_delay_s: 0.030  # 30 ms late
      command_jitter_s: 0.005  # +-5 ms
