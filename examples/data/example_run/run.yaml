# Synthetic example run written by scripts/make_example_run.cpp (deterministic).
robot: example differential-drive robot
notes: >-
  12 s; odometry 50 Hz, commands 20 Hz, images 10 Hz (32 x 24 PNG) on offset clocks; a disc of
  radius 1.2 m at (4.0, 0.8) halves the realized speed and adds yaw wobble.
camera: {width: 32, height: 24, hfov_deg: 69}
