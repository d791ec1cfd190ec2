# Faster on a CPU: a coarser rotation grid and shorter refinement (early stopping still on).
# image_scale 1.0: images at their own resolution (padded to multiples of 32) rather than fitted
# into the training canvas; on the demo's 320 x 240 renders (trained at scale 0.8) this raised
# accuracy at pi/6 on L0 from 0.71 to 0.95 at the same speed (docs/results.md).
grid:
  azimuths: 8
  elevations: 2
  thetas: 1
  locations: [9, 9]
  distances: 7
coarse:
  max_peaks: 4
  per_peak: 2
refine:
  steps: 150
  milestones: [60, 110]
  # patience 25 (not 50), second round and flip check 40 steps (not 60): 1.20 -> 0.80 s an
  # image (bench/infer_speed.py --images, 40 ladder images, 2 idle cores), accuracy equal within
  # the method's noise on 2 x 40 ladders (docs/results.md, "Shorter refinement", session 16)
  patience: 25
  # the loss's background model: the training's clutter queue (T log(w sum_k exp(f.b_k/T)),
  # w 5e-4) instead of its mean: on 3 x 60 fresh ladders and two models (shipped, denoised
  # training) acc @ pi/6 over L1-L3 +0.048 [+0.012, +0.081] and +0.043 [+0.004, +0.082],
  # L0 +0.011 and +0.039 (docs/results.md, "The clutter bank in the fine stage", session 17)
  clutter: bank
estimate:
  multi_object: true
  second_round_steps: 40
  flip_steps: 40
image_scale: 1.0
