# Study 4: the controllers on a robot that is not the one they were designed for. The eight
# (§V.C) on the Pioneer 3AT plant with odometry noise (1 cm, 0.02 rad per sample), a command
# delay of 0 to 3 samples (0.3 s), and the robot's velocity loop either the nominal one
# (p3dx-aurora, the set preview-gn and the optimum's default assume) or another published one
# (p3dx-laser: model error). Every controller keeps its nominal model (none is told the delay):
# what a controller tuned on the datasheet does on the real robot. 30 seeds per point, the
# same noise for every controller (paired comparisons); nmpc is left out (a 90 s run takes
# seconds, not milliseconds: 240 of its runs would double the study's time).
# 4 delays × 2 loops × 8 controllers × 30 seeds = 1,920 runs (14 min on 2 cores; 41 min beside other work).
#   trapctl sweep configs/sweeps/robustness.yaml
name: robustness
base: ../eight.yaml
controllers: [c1, c2, c3, c4, euler, tanh, ltv-mpc, preview-gn]
grid:
  robot.noise: [{position_std: 0.01, heading_std: 0.02}]   # m, rad
  robot.delay_samples: [0, 1, 2, 3]
  robot.preset: [p3dx-aurora, p3dx-laser]
seeds: 30
seed: 2026
