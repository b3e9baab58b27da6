# The paper's eight (configs/eight.yaml) with the pure-pursuit controller of this folder, named
# by a target (no install needed): `variant: custom`, the file relative to this spec.
# trapctl compare examples/pure-pursuit/eight.yaml --controllers c1,c2,c3,c4,custom
name: eight-pure-pursuit
sample_time: 0.1      # T0, s
duration: 90.0        # s
limits:
  v_max: 0.55         # m/s
  w_max: 0.5          # rad/s
trajectory:
  type: eight
  start: [1.0, -1.0]  # m
controller:
  variant: custom
  target: trapctl_pure_pursuit.py:PurePursuit
  params:
    lookahead: 0.6    # m
robot:
  model: pioneer3at
  initial_pose: [0.0, 0.0, 0.0]   # x m, y m, theta rad
seed: 0
