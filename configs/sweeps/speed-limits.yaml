# Study 1: where does C1 (gains by the per-sample NLP) beat C2 (fixed gains and a
# saturator)? The paper's circle (r = 1.5 m, V_ref = 0.3 m/s, W_ref = 0.2 rad/s) and eight
# (peak V_ref 0.26 m/s, peak |W_ref| 0.42 rad/s), Pioneer 3AT plant, 90 s, robot at the origin.
# The reference is fixed and the limits move, so the axes are V_max against the reference
# speed and W_max against the reference turn rate (the ratios are what matters).
# 2 trajectories × 8 V_max × 8 W_max × {c1, c2} = 256 runs (about 10 s on 2 cores).
#   trapctl sweep configs/sweeps/speed-limits.yaml
name: speed-limits
base: ../circle.yaml
controllers: [c1, c2]
grid:
  trajectory:
    - {type: circle, radius: 1.5, speed: 0.3, start: [1.0, 0.5]}
    - {type: eight, start: [1.0, -1.0], amplitude_x: 1.5, amplitude_y: 1.0, period: 60.0}
  limits.v_max: [0.32, 0.36, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7]     # m/s
  limits.w_max: [0.22, 0.26, 0.3, 0.35, 0.4, 0.5, 0.65, 0.8]     # rad/s
seed: 0
