# Study 3: the sample time T0 from 0.02 s to 0.3 s (the paper uses 0.1 s) for
# C1, C2 and C3 on the circle, the eight and the square, with the kinematic plant (exact
# unicycle, command held over the sample) and the Pioneer 3AT plant (its velocity loop lags
# the command); 90 s, the paper's limits (V_max 0.55 m/s, W_max 0.5 rad/s).
# 3 trajectories × 2 plants × 8 T0 × 3 controllers = 144 runs (about 15 s on 2 cores).
#   trapctl sweep configs/sweeps/sample-time.yaml
name: sample-time
base: ../circle.yaml
controllers: [c1, c2, c3]
grid:
  trajectory:
    - {type: circle, radius: 1.5, speed: 0.3, start: [1.0, 0.5]}
    - {type: eight, start: [1.0, -1.0], amplitude_x: 1.5, amplitude_y: 1.0, period: 60.0}
    - {type: square, side: 2.0, speed: 0.3, start: [1.0, 1.0]}
  robot:
    - {model: kinematic, initial_pose: [0.0, 0.0, 0.0]}
    - {model: pioneer3at, initial_pose: [0.0, 0.0, 0.0]}
  sample_time: [0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3]    # s
seed: 0
