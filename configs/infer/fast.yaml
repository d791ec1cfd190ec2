# Faster on a CPU: a coarser rotation grid and shorter refinement (early stopping still on).
# image_scale 1.0: images at their own resolution (padded to multiples of 32) rather than fitted
# into the training canvas; on the demo's 320 x 240 renders (trained at scale 0.8) this raised
# accuracy at pi/6 on L0 from 0.71 to 0.95 at the same speed (README, "Results").
grid:
  azimuths: 8
  elevations: 2
  thetas: 1
  locations: [9, 9]
  distances: 7
coarse:
  max_peaks: 4
  # three distinct rotations per peak (and per box with --init boxes): on 40 scenes per level
  # with a 2000-step model, L0-L3 0.985/0.855/0.683/0.559 -> 1.000/0.871/0.700/0.588 at the
  # same time (README, "Results")
  per_peak: 3
refine:
  steps: 150
  milestones: [60, 110]
estimate:
  multi_object: true
  second_round_steps: 60
image_scale: 1.0
