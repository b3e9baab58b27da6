# A reference read from a file (trajectory type csv): the eight of configs/eight.yaml, given as
# rows t,x,y at irregular times (path-eight.csv, beside this file) and followed through their cubic spline.
# loop: true repeats the lap (the file's last row repeats its first position at t = 60 s).
# Robot at the origin; T0 = 0.1 s, V_max = 0.55 m/s, W_max = 0.5 rad/s, as in the paper's §V.C.
name: csv
sample_time: 0.1      # T0, s
duration: 90.0        # s
limits:
  v_max: 0.55         # m/s
  w_max: 0.5          # rad/s
trajectory:
  type: csv
  file: path-eight.csv  # relative to this file's folder
  loop: true
controller:
  variant: c1
robot:
  model: pioneer3at
  initial_pose: [0.0, 0.0, 0.0]   # x m, y m, theta rad
seed: 0
