# Elbow flexion and extension, right arm: bend the elbow (J5) to 0.9 rad and stretch it to
# -0.3 rad, with the shoulder (J3) held slightly raised.  Schema: docs/exercises.md.
name: Elbow flexion-extension
description: Right elbow (J5) bent and stretched twice, shoulder (J3) held at 0.2 rad.
mode: robot_in_charge
joints: [right_j3, right_j5]
repetitions: 2
waypoints:
  - positions_rad: [0.2, 0.9]    # flexed
    duration_s: 3.5
    hold_s: 0.5
  - positions_rad: [0.2, -0.3]   # extended
    duration_s: 4.0
    hold_s: 0.5
