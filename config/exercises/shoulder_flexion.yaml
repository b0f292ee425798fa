# Shoulder flexion, right arm: raise the upper arm (J3) to 0.6 rad, hold, lower it again.
# Schema: docs/exercises.md.  Positions in rad (0 = the stroke centre), times in s.
name: Shoulder flexion
description: Right shoulder (J3) raised to 0.6 rad and lowered, twice.
mode: robot_in_charge
joints: [right_j3]
repetitions: 2
waypoints:
  - positions_rad: [0.6]     # raised
    duration_s: 2.5          # from where the arm is (home: 0 rad)
    hold_s: 1.0
  - positions_rad: [0.0]     # lowered
    duration_s: 2.5
    hold_s: 0.5
