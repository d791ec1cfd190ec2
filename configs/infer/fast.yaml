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
estimate:
  multi_object: true
  second_round_steps: 60
image_scale: 1.0
