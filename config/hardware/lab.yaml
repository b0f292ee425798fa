# The lab hardware profile of sim_plant (the node's defaults): datasheet figures of the parts
# a lab would use, each with its source; the sources and assumptions are in docs/plant.md
# ("The hardware model"). Load after config/exo_pneumatic.yaml:
#   --ros-args --params-file config/exo_pneumatic.yaml --params-file config/hardware/lab.yaml
/**:
  ros__parameters:
    hardware:
      # Festo MH1 miniature solenoid valves (brochure "Solenoid valves MH1, miniature",
      # 2010/01): response time about 4 ms; taken as 3 ms dead time + 1 ms stroke (assumed).
      valve_open_dead_time_s: 0.003
      valve_open_switch_time_s: 0.001
      valve_close_dead_time_s: 0.003  # the same 4 ms quoted for both directions
      valve_close_switch_time_s: 0.001
      # Honeywell TruStability HSC, 0-10 bar absolute (HSC...010BA..A), 14-bit digital,
      # transfer function A: 10-90 % of 2^14 counts (1638-14746), datasheet 50099148.
      pressure_noise_std_pa: 100.0  # no noise figure in the datasheet: 1.3 counts rms assumed
      pressure_lag_s: 0.001  # output updated at about 2 kHz (digital): 1 ms lag assumed
      pressure_resolution_pa: 76.28928898382667  # 1 MPa / (14746 - 1638) counts
      # ams AS5048A 14-bit magnetic rotary encoder (datasheet v1-06): 0.0219 deg/LSB,
      # sensor output noise 0.06 deg rms (the datasheet's maximum).
      encoder_resolution_rad: 0.0003834951969714103  # 2 pi / 2^14
      encoder_noise_std_rad: 0.0010471975511965976  # 0.06 deg
      velocity_filter_s: 0.02  # the driver's first-order velocity filter (our choice, 8 Hz)
      # Drive PC to the valve board over a USB / EtherCAT I/O link at 1 kHz (assumed).
      command_delay_s: 0.003
      command_jitter_s: 0.001
