# Study 2: the paper's controller comparison on the eight (§V.C, Fig. 17) with a
# realistic robot: the Pioneer 3AT velocity loop, odometry noise (1 cm, 0.02 rad per sample)
# and a command delay of 0 or 2 samples (0.2 s). 30 seeds per point: each seed draws other
# noise, the same for every controller (paired comparisons). All six controllers.
# 2 delays × 6 controllers × 30 seeds = 360 runs (about 20 s on 2 cores).
#   trapctl sweep configs/sweeps/noise.yaml
name: noise
base: ../eight.yaml
controllers: [c1, c2, c3, c4, euler, tanh]
grid:
  robot.noise: [{position_std: 0.01, heading_std: 0.02}]   # m, rad
  robot.delay_samples: [0, 2]
seeds: 30
seed: 2026
